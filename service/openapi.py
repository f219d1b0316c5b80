"""``python -m service.openapi > openapi.yaml``: print the app's OpenAPI schema as YAML.

The checked-in openapi.yaml must equal this output (a test compares them).
"""

from __future__ import annotations

import sys
from typing import Any

import yaml

from service.main import create_app
from service.settings import Settings


def schema() -> dict[str, Any]:
    """The OpenAPI document the app serves (no database is opened)."""
    return create_app(Settings()).openapi()


def render() -> str:
    return yaml.safe_dump(schema(), sort_keys=False, allow_unicode=True, width=100)


def main() -> int:
    sys.stdout.write(render())
    return 0


if __name__ == "__main__":
    sys.exit(main())
