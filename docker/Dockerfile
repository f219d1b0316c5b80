# The undistort service image.
#
# The build context holds only wheels/ (the project's wheel and a wheel of every
# dependency), made on the host by docker/build-context.sh, so the build needs no
# network, as on an air-gapped inspection line:
#
#   docker/build-context.sh /tmp/undistort-context
#   docker build -f docker/Dockerfile -t undistort /tmp/undistort-context
#
# Configuration is by environment variables only (UNDISTORT_*; see docs/deployment.md,
# section Settings). The smoke test (docker/smoke-test.sh) builds it with podman
# from a local Debian bookworm base image (--build-arg BASE_IMAGE=...).

ARG BASE_IMAGE=python:3.11-slim-bookworm

# ---- build: a virtual environment in /opt/undistort, from the wheelhouse only ----
FROM ${BASE_IMAGE} AS build

ENV PIP_DISABLE_PIP_VERSION_CHECK=1 \
    PIP_NO_CACHE_DIR=1
COPY wheels/ /wheels/
RUN python3 -m venv /opt/undistort \
    && /opt/undistort/bin/pip install --no-index --find-links=/wheels --no-cache-dir 'undistort[service,postgres]' \
    && /opt/undistort/bin/python -c "import cv2, numba, calib, service" \
    && /opt/undistort/bin/undistort --help >/dev/null

# ---- runtime: the same base, the venv, a non-root user ----
FROM ${BASE_IMAGE}

COPY --from=build /opt/undistort /opt/undistort

# NUMBA_CACHE_DIR: the library's kernels use numba's cache=True, and site-packages
# is not writable for the service user. MPLCONFIGDIR likewise for matplotlib.
ENV PATH=/opt/undistort/bin:${PATH} \
    PYTHONUNBUFFERED=1 \
    PYTHONDONTWRITEBYTECODE=1 \
    HOME=/home/undistort \
    NUMBA_CACHE_DIR=/var/cache/undistort/numba \
    MPLCONFIGDIR=/home/undistort/.config/matplotlib \
    UNDISTORT_DATA_DIR=/data

# A fixed numeric uid, so orchestrators can check runAsNonRoot and volumes can be
# chowned. The import check fails the build, not the deployment, when a native
# dependency cannot load (opencv headless needs no libGL; numba needs llvmlite).
# It runs before the chown: importing calib as root makes numba create its cache
# folders, which the service user must own.
RUN python3 -c "import cv2, numba, numpy, scipy, calib, service; print('cv2', cv2.__version__, 'numba', numba.__version__)" \
    && groupadd --system --gid 10001 undistort \
    && useradd --system --uid 10001 --gid undistort --create-home \
        --home-dir /home/undistort --shell /usr/sbin/nologin undistort \
    && mkdir -p /data /var/cache/undistort/numba \
    && chown -R undistort:undistort /data /var/cache/undistort

USER 10001:10001
WORKDIR /data
VOLUME ["/data"]
EXPOSE 8000

# python, not curl: the slim base has no curl. Exits non-zero unless /healthz is 200.
HEALTHCHECK --interval=30s --timeout=5s --start-period=30s --retries=3 \
    CMD ["python3", "-c", "import sys, urllib.request; sys.exit(urllib.request.urlopen('http://127.0.0.1:8000/healthz', timeout=4).status != 200)"]

# Exec form: the server is PID 1 and receives SIGTERM itself (uvicorn then stops
# accepting, finishes in-flight requests, and the service marks running jobs
# interrupted). Extra arguments (e.g. --workers 2) are appended by `docker run`.
ENTRYPOINT ["undistort", "serve", "--host", "0.0.0.0"]
