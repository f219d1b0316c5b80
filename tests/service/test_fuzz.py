"""Fuzzing the running server from openapi.yaml (schemathesis): no 5xx, every response conforms.

The server is ``undistort serve`` on a loopback port with SQLite in a temporary
directory, seeded with one calibrated camera; half of the generated camera ids
are that camera, so the fuzzer reaches the profile, maps, image and points
code and not only the 404 of an unknown id. Each operation gets
``UNDISTORT_FUZZ_EXAMPLES`` examples (default 12, a minute or two on two
cores); ``python -m bench.fuzz`` runs the same test with many more.
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from pathlib import Path

import httpx
import pytest
import schemathesis
from hypothesis import HealthCheck, settings
from schemathesis import checks
from schemathesis.config import SchemathesisConfig
from schemathesis.core.media_types import YAML_MEDIA_TYPES

from tests.support import boards
from tests.support.server import Server, start_server
from tests.support.service import ROOT

CAM = "fuzz-cam"
#: Tokens are on, as on the line: the fuzzer sends the write token, and its
#: requests without one must be refused.
TOKEN = "fuzz-write-token"
AUTH = {"Authorization": f"Bearer {TOKEN}"}
ENV = {
    "UNDISTORT_JOB_WORKERS": "1",
    "UNDISTORT_API_TOKENS": TOKEN,
    "UNDISTORT_READ_TOKENS": "fuzz-read-token",
    # Small limits: a map or image as large as the defaults allow takes seconds to
    # build on a shared machine, and the fuzzer would mostly be waiting on them.
    "UNDISTORT_MAX_MAP_PIXELS": str(1280 * 960),
    "UNDISTORT_MAX_IMAGE_PIXELS": str(1280 * 960),
}
EXAMPLES = int(os.environ.get("UNDISTORT_FUZZ_EXAMPLES", "12"))

CONFIG = SchemathesisConfig.from_dict(
    {
        "dictionaries": {"cameras": {"values": [CAM]}},
        "parameters": {"path.camera_id": {"dictionary": "cameras", "probability": 0.5}},
        "auth": {"openapi": {"bearer": {"bearer": TOKEN}}},
    }
)
schema = schemathesis.openapi.from_path(ROOT / "openapi.yaml", config=CONFIG)

#: "No 5xx, every response conforms to the schema"; invalid data, missing or wrong
#: tokens and undocumented methods are refused.
CHECKS = [
    checks.not_a_server_error,
    checks.status_code_conformance,
    checks.content_type_conformance,
    checks.response_headers_conformance,
    checks.response_schema_conformance,
    checks.negative_data_rejection,
    checks.ignored_auth,
    checks.unsupported_method,
    checks.missing_required_header,
]


@schemathesis.deserializer(*YAML_MEDIA_TYPES)  # all of them: any matches application/yaml
def yaml_document_text(
    ctx: schemathesis.DeserializationContext, response: schemathesis.Response
) -> str:
    """The profile exports are declared ``application/yaml`` with ``type: string``: the
    document's text is the value to check. (Parsing it would fail on OpenCV's own
    FileStorage header ``%YAML:1.0``, which no YAML 1.1 parser takes; test_api_profiles.py
    checks that OpenCV reads the export.)"""
    return response.content.decode(response.encoding or "utf-8")


def seed(http: httpx.Client) -> None:
    """Make sure the calibrated camera exists (a fuzzed DELETE may have removed it)."""
    if http.get(f"/cameras/{CAM}").status_code == 404:
        assert http.post("/cameras", json={"id": CAM}).status_code == 201
        r = http.put(f"/cameras/{CAM}/profile", content=boards.true_profile().to_json())
        assert r.status_code == 201, r.text


@pytest.fixture(scope="module")
def fuzz_server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Server]:
    """The fuzzed server; once every test that used it has run (whichever ran, in
    whatever order), its log must hold no traceback: nothing crashed inside it either."""
    server = start_server(tmp_path_factory.mktemp("fuzz"), ENV)
    try:
        with server.client(headers=AUTH) as http:
            seed(http)
        yield server
        with server.client(headers=AUTH) as http:
            assert http.get("/healthz").status_code == 200
        text = Path(server.log).read_text(errors="replace")
        assert "Traceback" not in text, text[-4000:]
    finally:
        server.stop()


@pytest.fixture(scope="module")
def http(fuzz_server: Server) -> Iterator[httpx.Client]:
    with fuzz_server.client(headers=AUTH) as client:
        yield client


@schema.parametrize()
@settings(
    max_examples=EXAMPLES,
    deadline=None,
    suppress_health_check=list(HealthCheck),
    derandomize=True,
)
def test_operation_conforms_to_openapi(
    case: schemathesis.Case, fuzz_server: Server, http: httpx.Client
) -> None:
    case.call_and_validate(base_url=fuzz_server.url, checks=CHECKS)
    if case.method.upper() == "DELETE":
        seed(http)
