"""openapi.yaml at the repository root is the schema the app serves."""

from __future__ import annotations

from pathlib import Path

import yaml
from fastapi.testclient import TestClient

from service.openapi import render, schema

OPENAPI = Path(__file__).resolve().parents[2] / "openapi.yaml"


def test_checked_in_openapi_is_the_apps_schema() -> None:
    checked_in = yaml.safe_load(OPENAPI.read_text())
    assert checked_in == schema(), (
        "openapi.yaml differs from the app's schema; regenerate it with "
        "`.venv/bin/python -m service.openapi > openapi.yaml`"
    )
    assert OPENAPI.read_text() == render()


def test_served_schema_is_the_same(client: TestClient) -> None:
    assert client.get("/openapi.json").json() == schema()


def test_every_error_response_is_documented_with_the_error_body() -> None:
    doc = schema()
    body = doc["components"]["schemas"]["ErrorBody"]
    assert body["required"] == ["error", "detail"]
    for path, methods in doc["paths"].items():
        for method, op in methods.items():
            for status, response in op["responses"].items():
                if status.startswith(("4", "5")):
                    ref = response["content"]["application/json"]["schema"]["$ref"]
                    assert ref.endswith("/ErrorBody"), (path, method, status)
