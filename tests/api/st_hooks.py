"""schemathesis hooks for tests/api/test_schemathesis.py (loaded with SCHEMATHESIS_HOOKS; not a test module).

``validator_agrees_with_schema``: a request the OpenAPI schema allows is never refused by the request
validator (a 422 of ``kind`` ``validation``). A 422 of another kind (a goal in a wall, a map that does not
parse) is allowed for the operations listed in tests/api/schemathesis.toml: JSON Schema cannot say where
the walls are.
"""

from __future__ import annotations

import schemathesis


@schemathesis.check
def validator_agrees_with_schema(ctx, response, case):  # type: ignore[no-untyped-def]
    meta = case.meta
    if meta is None or not meta.generation.mode.is_positive or response.status_code != 422:
        return None
    try:
        body = response.json()
    except Exception:  # noqa: BLE001 - not our Problem body: other checks judge it
        return None
    if isinstance(body, dict) and body.get("kind") == "validation":
        raise AssertionError(f"a schema-valid request was refused by the validator: {body.get('message') or body}")
    return None
