"""Schemathesis fuzzes every operation of /openapi.json: no server errors, and responses match the schema.

Runs against a throwaway server (its own temporary data folder), at most 20 examples per operation, derandomized
so that a failure reproduces.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import schemathesis
from hypothesis import HealthCheck, given, settings
from schemathesis.checks import not_a_server_error
from schemathesis.specs.openapi.checks import (
    content_type_conformance,
    response_schema_conformance,
    status_code_conformance,
)

CHECKS = [not_a_server_error, status_code_conformance, content_type_conformance, response_schema_conformance]
#: Server-sent event streams never end by themselves; they have their own tests.
STREAMS = {"/events"}


def _fuzz(operation: Any, checks: list[Any]) -> Callable[[], None]:
    @given(case=operation.as_strategy())
    @settings(max_examples=20, deadline=None, suppress_health_check=list(HealthCheck), derandomize=True,
              database=None)
    def run(case: Any) -> None:
        case.call_and_validate(checks=checks)

    return run  # type: ignore[no-any-return]


def test_every_operation(module_server) -> None:  # type: ignore[no-untyped-def]
    schema = schemathesis.openapi.from_url(f"{module_server.url}/openapi.json")
    labels = []
    for result in schema.get_all_operations():
        operation = result.ok()
        labels.append(operation.label)
        if operation.path in STREAMS:
            continue
        _fuzz(operation, CHECKS)()
    assert "POST /observe" in labels and "POST /cells/{cell}/import" in labels and len(labels) >= 14
