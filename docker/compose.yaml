# The service scaled out: two replicas of the undistort image sharing one
# PostgreSQL database (a calibration posted to either is served by both).
#
#   docker/build-context.sh /tmp/undistort-context
#   docker build -f docker/Dockerfile -t undistort:latest /tmp/undistort-context
#   export POSTGRES_PASSWORD=... UNDISTORT_API_TOKENS=...    # never written in this file
#   docker compose -p undistort -f docker/compose.yaml up -d
#
# The replicas answer on ${UNDISTORT_BIND:-127.0.0.1}:8001 and :8002; put the line's
# load balancer (or a reverse proxy) in front of both. See docs/deployment.md.

x-undistort: &undistort
  image: ${UNDISTORT_IMAGE:-undistort:latest}
  restart: unless-stopped
  depends_on:
    db:
      condition: service_healthy
  environment:
    UNDISTORT_DATABASE_URL: postgresql+psycopg://undistort:${POSTGRES_PASSWORD:?set POSTGRES_PASSWORD}@db:5432/undistort
    UNDISTORT_API_TOKENS: ${UNDISTORT_API_TOKENS:?set UNDISTORT_API_TOKENS (comma-separated bearer tokens)}
    UNDISTORT_READ_TOKENS: ${UNDISTORT_READ_TOKENS:-}
    UNDISTORT_JOB_WORKERS: ${UNDISTORT_JOB_WORKERS:-1}
    UNDISTORT_MAP_CACHE_BYTES: ${UNDISTORT_MAP_CACHE_BYTES:-536870912}
    UNDISTORT_TABLE_POOL_BYTES: ${UNDISTORT_TABLE_POOL_BYTES:-67108864}
  volumes:
    # With PostgreSQL the database is not here; the volume keeps the data dir
    # writable and persistent for whatever the service keeps beside it.
    - undistort-data:/data
  # SIGTERM, then this long for running requests to finish and jobs to be marked
  # interrupted before SIGKILL.
  stop_grace_period: 30s

services:
  db:
    image: ${POSTGRES_IMAGE:-postgres:16-bookworm}
    restart: unless-stopped
    environment:
      POSTGRES_USER: undistort
      POSTGRES_DB: undistort
      POSTGRES_PASSWORD: ${POSTGRES_PASSWORD:?set POSTGRES_PASSWORD}
    volumes:
      - pgdata:/var/lib/postgresql/data
    healthcheck:
      test: ["CMD", "pg_isready", "-U", "undistort", "-d", "undistort"]
      interval: 5s
      timeout: 3s
      retries: 20

  undistort-1:
    <<: *undistort
    ports:
      - "${UNDISTORT_BIND:-127.0.0.1}:8001:8000"

  undistort-2:
    <<: *undistort
    ports:
      - "${UNDISTORT_BIND:-127.0.0.1}:8002:8000"

volumes:
  pgdata:
  undistort-data:
