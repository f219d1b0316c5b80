#!/usr/bin/env bash
# Container smoke test: build docker/Dockerfile with podman on this machine and
# exercise the image for real over HTTP on 127.0.0.1 (see ../shared/docs/containers.md).
#
#   sudo docker/smoke-test.sh        # as root; CI runs it from .ci/run
#
# It installs what it lacks (podman buildah runc debootstrap docker-compose, by apt),
# builds a Debian bookworm base image with debootstrap once (cached as a tarball in
# $UNDISTORT_SMOKE_DIR, default /var/tmp/undistort-smoke), builds the project's
# wheelhouse on the host, builds the image, then: waits for /healthz, creates a
# camera, posts simulated checkerboards, polls the job, checks the served maps
# against the host's calib.maps.build_maps, runs the image's HEALTHCHECK, sends
# SIGTERM during a calibration and checks a clean, bounded exit, starts a new
# container on the same volume that runs the job SIGTERM put back in the queue,
# then runs two replicas on one PostgreSQL database (its own, made and dropped on the server at
# 127.0.0.1:5432) as docker/compose.yaml deploys them. Every container, volume,
# network, image and database it created is removed on exit. Any failure exits
# non-zero with a message starting "smoke-test: FAILED"; nothing is skipped.
set -euo pipefail
# The whole script is one { ... } block, so bash reads it completely before running
# it: editing or checking out this file during a run cannot change the run.
{

root=$(cd "$(dirname "$0")/.." && pwd)
scratch=${UNDISTORT_SMOKE_DIR:-/var/tmp/undistort-smoke}
python=$root/.venv/bin/python
run_id=smoke-$$
image=localhost/undistort:$run_id
base_image=localhost/bookworm-py:local
network=undistort-$run_id
volume=undistort-data-$run_id
token=smoke-token-$$-$RANDOM
mirror=${DEBIAN_MIRROR:-}

# PostgreSQL on this machine's loopback (CI starts it); the test makes and drops its own database.
pg_admin=${UNDISTORT_SMOKE_PG_ADMIN_URL:-postgresql://postgres@127.0.0.1:5432/postgres}
pg_admin_host=${pg_admin#*@}
pg_admin_host=${pg_admin_host%%/*}
pg_db=undistort_smoke_$$
pg_url=postgresql+psycopg://${pg_admin#postgresql://}
pg_url=${pg_url%/*}/$pg_db
pg_created=false

HEALTH_TIMEOUT=90  # s from `podman run` to /healthz answering
STOP_TIMEOUT=30    # s from SIGTERM to the container's exit

t0=$SECONDS
log() { printf '[smoke %3ds] %s\n' "$((SECONDS - t0))" "$*" >&2; }
die() {
    printf 'smoke-test: FAILED: %s\n' "$*" >&2
    exit 1
}

[[ $(id -u) == 0 ]] || die "run as root (podman with runc and vfs storage, apt-get, debootstrap)"

# ---- tools -----------------------------------------------------------------------
missing=()
for tool in podman buildah runc debootstrap docker-compose; do
    command -v "$tool" >/dev/null || missing+=("$tool")
done
if ((${#missing[@]})); then
    log "installing ${missing[*]}"
    export DEBIAN_FRONTEND=noninteractive
    apt-get update -qq || die "apt-get update failed"
    apt-get install -y -qq --no-install-recommends "${missing[@]}" >/dev/null \
        || die "apt-get install ${missing[*]} failed"
fi
if [[ ! -x $python ]]; then
    log "no .venv: creating it with make"
    make -C "$root" .venv/.installed >/dev/null || die "could not create $root/.venv"
fi

mkdir -p "$scratch"
work=$(mktemp -d "$scratch/run.XXXXXX")
export CONTAINERS_CONF=$root/docker/containers.conf
# Storage of our own (vfs) so nothing is shared with other podman users of the machine.
# Run state on tmpfs (/run), so that a reboot cannot leave stale locks behind.
podman_args=(--root "$scratch/storage" --runroot /run/undistort-smoke --storage-driver vfs)
pm() { podman "${podman_args[@]}" "$@"; }
if ! pm info >"$work/podman-info.log" 2>&1; then
    # Only the base tarball is kept between runs: the private storage can go.
    log "resetting the private podman storage in $scratch/storage ($(tail -1 "$work/podman-info.log"))"
    rm -rf "$scratch/storage" /run/undistort-smoke
    pm info >"$work/podman-info.log" 2>&1 || {
        cat "$work/podman-info.log" >&2
        die "podman does not work here (log above)"
    }
fi

# What a run killed before its clean-up left (names carry the run's pid): remove it.
stale() { # NAME: true when NAME belongs to a smoke run whose process is gone
    [[ $1 =~ smoke-([0-9]+) ]] || return 1
    [[ ${BASH_REMATCH[1]} != "$$" ]] && ! kill -0 "${BASH_REMATCH[1]}" 2>/dev/null
}
sweep_stale() {
    local kind name names
    for kind in container image volume network; do
        case $kind in
            container) names=$(pm ps -a --format '{{.Names}}' || true) ;;
            image) names=$(pm images --format '{{.Repository}}:{{.Tag}}' || true) ;;
            volume) names=$(pm volume ls --format '{{.Name}}' || true) ;;
            network) names=$(pm network ls --format '{{.Name}}' || true) ;;
        esac
        for name in $names; do
            if stale "$name"; then
                case $kind in
                    container) pm rm -f -v -t 0 "$name" ;;
                    image) pm rmi -f "$name" ;;
                    *) pm "$kind" rm -f "$name" ;;
                esac >/dev/null 2>&1
                log "removed $kind $name, left by an earlier run"
            fi
        done
    done
}
sweep_stale

containers=()
problems=()  # checks that failed without stopping the rest; reported at the end
bridge=
# shellcheck disable=SC2317  # called by the EXIT trap
cleanup() {
    local status=$?
    set +e
    for c in "${containers[@]}"; do
        pm rm -f -v -t 0 "$c" >/dev/null 2>&1
    done
    pm volume rm -f "$volume" >/dev/null 2>&1
    if $pg_created; then
        "${client[@]}" pg-drop "$pg_admin" "$pg_db" >/dev/null 2>&1 \
            || echo "smoke-test: warning: could not drop database $pg_db" >&2
    fi
    pm network rm -f "$network" >/dev/null 2>&1
    # CNI normally deletes the bridge with the network; make sure it is gone.
    if [[ -n $bridge ]] && ip link show "$bridge" >/dev/null 2>&1; then
        ip link delete "$bridge" >/dev/null 2>&1
    fi
    pm rmi -f "$image" "$base_image" >/dev/null 2>&1
    rm -rf "$work"
    local left
    left=$(pm ps -a --filter "name=$run_id" --format '{{.Names}}' 2>/dev/null)
    [[ -z $left ]] || echo "smoke-test: warning: containers left: $left" >&2
    if ((status == 0)); then
        log "passed; cleaned up"
    else
        echo "smoke-test: FAILED (exit $status) after $((SECONDS - t0)) s; cleaned up" >&2
    fi
    exit "$status"
}
trap cleanup EXIT
trap 'exit 130' INT TERM

dump_logs() {
    echo "---- podman logs $1 (last 60 lines, job polls left out) ----" >&2
    pm logs "$1" 2>&1 | grep -v '"GET /calibrations/' | tail -60 >&2 || true
    echo "----" >&2
}

# ---- static checks -----------------------------------------------------------------
log "compose file: docker-compose config"
POSTGRES_PASSWORD=smoke UNDISTORT_API_TOKENS=smoke \
    docker-compose -f "$root/docker/compose.yaml" config -q \
    || die "docker/compose.yaml is not a valid compose file"

# ---- base image (debootstrap once, then a cached tarball) ------------------------
tarball=$scratch/bookworm-py.tar
if [[ ! -s $tarball ]]; then
    if [[ -z $mirror ]]; then
        # The Debian mirror apt is configured with (deb822 or one-line sources).
        mirror=$({ grep -rhoE '(URIs:|deb) +https?://[^ ]+/debian/?( |$)' /etc/apt/sources.list \
            /etc/apt/sources.list.d/ 2>/dev/null || true; } | awk 'NR == 1 {print $2}')
    fi
    [[ -n $mirror ]] || die "no Debian mirror found in /etc/apt (set DEBIAN_MIRROR)"
    log "base image: debootstrap bookworm from $mirror (once; cached in $tarball)"
    rootfs=$work/rootfs
    debootstrap --variant=minbase --include=python3,python3-venv bookworm "$rootfs" "$mirror" \
        >"$work/debootstrap.log" 2>&1 || {
        tail -20 "$work/debootstrap.log" >&2
        die "debootstrap failed (log above)"
    }
    rm -rf "$rootfs"/var/cache/apt/archives/*.deb "$rootfs"/var/lib/apt/lists/*
    tar -C "$rootfs" -cf "$tarball.tmp" . && mv "$tarball.tmp" "$tarball"
    rm -rf "$rootfs"
fi
pm import -q "$tarball" "$base_image" >/dev/null || die "podman import of $tarball failed"
log "base image $base_image imported"

# ---- wheelhouse and image ------------------------------------------------------------
log "wheelhouse: docker/build-context.sh"
"$root/docker/build-context.sh" "$work/context" >&2 || die "building the wheelhouse failed"

# The host side of the checks (client, reference maps) runs the very wheels the
# image installs, not the editable working tree, so both sides run the same code.
# Installed in the background while the image builds.
log "host venv from the same wheelhouse (the reference for the checks), in the background"
(
    "$python" -m venv "$work/venv" \
        && "$work/venv/bin/pip" install --quiet --disable-pip-version-check --no-index \
            --find-links "$work/context/wheels" 'undistort[service,postgres]'
) >"$work/venv.log" 2>&1 &
venv_pid=$!
client=("$work/venv/bin/python" "$root/docker/smoke_client.py")

log "podman build $image"
build_start=$SECONDS
pm build --layers=false --isolation chroot --format docker \
    --build-arg BASE_IMAGE="$base_image" -f "$root/docker/Dockerfile" -t "$image" \
    "$work/context" >"$work/build.log" 2>&1 || {
    tail -40 "$work/build.log" >&2
    die "podman build failed (log above)"
}
log "image built in $((SECONDS - build_start)) s, $(pm image inspect --format '{{.Size}}' "$image" \
    | awk '{printf "%d MB", $1 / 1e6}')"

wait "$venv_pid" || {
    cat "$work/venv.log" >&2
    die "installing the wheelhouse into a host venv failed"
}

# ---- the image's contract ------------------------------------------------------------
user=$(pm image inspect --format '{{.Config.User}}' "$image")
[[ -n $user && ${user%%:*} != 0 && ${user%%:*} != root ]] || die "image runs as root ($user)"
pm image inspect --format '{{json .Config.Healthcheck}}' "$image" | grep -q healthz \
    || die "image has no HEALTHCHECK on /healthz"
# numba caches only functions defined in files; NUMBA_CACHE_DIR takes precedence
# over the file's own __pycache__, so this checks that it is writable.
pm run --rm -i --network none --health-cmd none --entrypoint sh "$image" \
    -c 'cat >/tmp/probe.py && python3 /tmp/probe.py' 2> >(grep -v 'systemd connection' >&2) >&2 <<'EOF' \
    || die "the image cannot import cv2/numba or write its numba cache and data dirs"
import os, pathlib, cv2, numba
from numba import njit
assert os.getuid() != 0, "runs as root"
@njit(cache=True)
def one(x):
    return x + 1
assert one(1) == 2
cache = pathlib.Path(os.environ["NUMBA_CACHE_DIR"])
assert list(cache.rglob("probe*.nbi")), "numba wrote nothing to NUMBA_CACHE_DIR"
# The library's own kernels (cache=True, installed read-only in site-packages).
from calib import Intrinsics, make_model
from calib.maps import build_maps
lens = make_model("piecewise", {"f1": 0.97, "d1": -0.08, "f2": 0.90}, r2=0.8)
build_maps(Intrinsics(500.0, 0.0, 500.0, 319.5, 239.5), lens, (64, 48), alpha=0.0)
ours = [p.name for p in cache.rglob("*.nbi") if not p.name.startswith("probe.")]
assert ours, f"calib's numba kernels were not cached in {cache}: {list(cache.rglob('*'))}"
pathlib.Path(os.environ["UNDISTORT_DATA_DIR"], ".probe").touch()
print("image: uid", os.getuid(), "cv2", cv2.__version__, "numba", numba.__version__,
      f"; data dir writable; {len(ours)} calib kernels cached in NUMBA_CACHE_DIR")
EOF

# ---- run it ---------------------------------------------------------------------------
free_port() { "$python" -c 'import socket; s = socket.socket(); s.bind(("127.0.0.1", 0)); print(s.getsockname()[1])'; }
pm network create "$network" >/dev/null || die "podman network create failed"
bridge=$(pm network inspect --format '{{.NetworkInterface}}' "$network")
pm volume create "$volume" >/dev/null || die "podman volume create failed"

start() { # NAME PORT [sqlite|postgres]: a container published on 127.0.0.1 only
    containers+=("$1")
    local where=(--network "$network" -p "127.0.0.1:$2:8000" -v "$volume:/data") args=()
    if [[ ${3:-sqlite} == postgres ]]; then
        # The host's PostgreSQL listens on the host's loopback only: share the host's
        # network and bind the server to 127.0.0.1 (arguments after the image are
        # appended to the entrypoint; the last --host wins).
        where=(--network host -e UNDISTORT_DATABASE_URL="$pg_url")
        args=(--host 127.0.0.1 --port "$2")
    fi
    pm run -d --name "$1" "${where[@]}" -e UNDISTORT_API_TOKENS="$token" \
        -e UNDISTORT_JOB_WORKERS=1 --health-interval disable "$image" "${args[@]}" \
        >/dev/null 2>"$work/$1.run.log" || {
        cat "$work/$1.run.log" >&2
        die "podman run $1 failed"
    }
}

wait_healthy() { # NAME PORT
    local deadline=$((SECONDS + HEALTH_TIMEOUT))
    until "$python" -c "import sys, httpx; sys.exit(httpx.get('http://127.0.0.1:$2/healthz', timeout=2).status_code != 200)" 2>/dev/null; do
        if [[ $(pm inspect --format '{{.State.Running}}' "$1") != true ]]; then
            dump_logs "$1"
            die "container $1 exited before /healthz answered"
        fi
        if ((SECONDS > deadline)); then
            dump_logs "$1"
            die "/healthz on 127.0.0.1:$2 did not answer within $HEALTH_TIMEOUT s"
        fi
        sleep 0.5
    done
    log "$1 healthy on 127.0.0.1:$2"
}

stop() { # NAME [FLAG [PID]]: SIGTERM (then create FLAG, thaw PID); a clean exit within STOP_TIMEOUT
    local begin=$SECONDS code
    pm kill --signal TERM "$1" >/dev/null || die "podman kill -s TERM $1 failed"
    [[ -z ${2:-} ]] || touch "$2"
    [[ -z ${3:-} ]] || "${client[@]}" thaw "$3" || die "could not thaw the worker $3"
    code=$(timeout "$STOP_TIMEOUT" podman "${podman_args[@]}" wait "$1") || {
        dump_logs "$1"
        die "$1 did not exit within $STOP_TIMEOUT s of SIGTERM"
    }
    pm logs "$1" >"$work/$1.log" 2>&1 || true
    # 0: uvicorn returned; 143: it re-raised SIGTERM after its graceful shutdown.
    if [[ $code != 0 && $code != 143 ]] || ! grep -q "Application shutdown complete" "$work/$1.log" \
        || grep -q "Traceback" "$work/$1.log"; then
        dump_logs "$1"
        die "$1 did not stop cleanly on SIGTERM (exit $code)"
    fi
    log "$1 stopped on SIGTERM in $((SECONDS - begin)) s, exit $code"
}

port=$(free_port)
start "undistort-$run_id-a" "$port"
wait_healthy "undistort-$run_id-a" "$port"
url=http://127.0.0.1:$port

pm healthcheck run "undistort-$run_id-a" >/dev/null || die "the image's HEALTHCHECK fails on a healthy server"
log "HEALTHCHECK passes"

log "calibration over HTTP: camera, simulated checkerboards, job, maps vs build_maps"
"${client[@]}" calibrate "$url" --token "$token" --camera smoke-cam --save-profile "$work/profile.json" \
    || { dump_logs "undistort-$run_id-a"; die "the calibration walk-through failed"; }

if pm logs "undistort-$run_id-a" 2>&1 | grep -qiE "cannot cache|NumbaWarning"; then
    dump_logs "undistort-$run_id-a"
    die "numba warned in the service (cannot cache?)"
fi

log "SIGTERM during a calibration job"
# The calibration worker (UNDISTORT_JOB_WORKERS=1, started by the first job), by its
# host pid: frozen while it runs the job, so the job is surely running at SIGTERM.
workers=$(pm top "undistort-$run_id-a" hpid args | awk '/spawn_main/ {print $1}')
[[ $workers =~ ^[0-9]+$ ]] || die "expected one calibration worker process, found: '$workers'"
job=$("${client[@]}" start-job "$url" --token "$token" --camera smoke-cam --views 12 \
    --freeze "$workers") || die "could not queue the calibration to interrupt"
# ... and a request in flight: SIGTERM comes between the two halves of its body.
mkdir "$work/flags"
"${client[@]}" slow-request "$url" --token "$token" --flag-dir "$work/flags" &
slow_pid=$!
for _ in $(seq 600); do
    [[ -e $work/flags/started ]] || ! kill -0 "$slow_pid" 2>/dev/null && break
    sleep 0.1
done
[[ -e $work/flags/started ]] || die "the in-flight request did not start"
stop "undistort-$run_id-a" "$work/flags/go" "$workers"
wait "$slow_pid" || die "a request in flight when SIGTERM came was not answered"

port=$(free_port)
start "undistort-$run_id-b" "$port"
wait_healthy "undistort-$run_id-b" "$port"
log "a new container on the same volume: it runs the job SIGTERM put back in the queue"
if ! "${client[@]}" resumed "http://127.0.0.1:$port" --token "$token" --job "$job"; then
    dump_logs "undistort-$run_id-b"
    die "the job cut off by SIGTERM was not run to the end by the new container"
fi
stop "undistort-$run_id-b"

# ---- two replicas on one PostgreSQL database (what docker/compose.yaml deploys) ----
log "two replicas on one PostgreSQL database ($pg_admin_host)"
"${client[@]}" pg-create "$pg_admin" "$pg_db" || die "could not create database $pg_db on $pg_admin_host"
pg_created=true
port1=$(free_port)
port2=$port1
while [[ $port2 == "$port1" ]]; do port2=$(free_port); done
# Started together, as compose starts its replicas: both migrate the empty database.
start "undistort-$run_id-pg1" "$port1" postgres
start "undistort-$run_id-pg2" "$port2" postgres
wait_healthy "undistort-$run_id-pg1" "$port1"
wait_healthy "undistort-$run_id-pg2" "$port2"
"${client[@]}" replicas "http://127.0.0.1:$port1" --other "http://127.0.0.1:$port2" \
    --token "$token" --camera smoke-pg --profile "$work/profile.json" || {
    dump_logs "undistort-$run_id-pg1"
    dump_logs "undistort-$run_id-pg2"
    die "two replicas on one PostgreSQL database do not serve the same maps"
}
stop "undistort-$run_id-pg1"
stop "undistort-$run_id-pg2"

if ((${#problems[@]})); then
    die "$(printf '%s; ' "${problems[@]}")"
fi
log "all checks passed in $((SECONDS - t0)) s"
exit 0
}
