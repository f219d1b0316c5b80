#!/usr/bin/env bash
# Make sure the C++ client's tests (tests/clients/test_cpp_client.py) have their toolchain:
# `make test` runs this first. They build clients/cpp with CMake against Debian's OpenCV
# and libcurl, and compare its images with cv2.remap of Debian's python3-opencv (the same
# OpenCV library the client links: OpenCV 5's bilinear float maps round differently).
#
# Found: nothing to do. Missing and run as root with apt-get: installs the packages.
# Otherwise it fails, saying what to install: the C++ tests are required, never skipped.
set -euo pipefail

PACKAGES=(cmake g++ pkg-config libopencv-dev libcurl4-openssl-dev python3-opencv)

have() {
    command -v cmake >/dev/null 2>&1 && command -v g++ >/dev/null 2>&1 \
        && pkg-config --exists opencv4 libcurl 2>/dev/null \
        && /usr/bin/python3 -c 'import cv2' >/dev/null 2>&1
}

if have; then
    exit 0
fi
if [[ $(id -u) == 0 ]] && command -v apt-get >/dev/null 2>&1; then
    echo "ensure-cpp: installing the C++ client's toolchain (apt-get): ${PACKAGES[*]}" >&2
    if apt-get update -q >/dev/null \
        && DEBIAN_FRONTEND=noninteractive apt-get install -y -q --no-install-recommends "${PACKAGES[@]}" >/dev/null \
        && have; then
        exit 0
    fi
    echo "ensure-cpp: installing with apt-get failed (output above)" >&2
fi
cat >&2 <<MSG
ensure-cpp: the C++ client's toolchain is missing (cmake, g++, pkg-config, OpenCV and libcurl
headers, Debian's python3-opencv). Install it with
    sudo apt-get install ${PACKAGES[*]}
then run \`make test\` again.
MSG
exit 1
