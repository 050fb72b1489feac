"""Schema-driven fuzzing of the front door's REST API (schemathesis): no request may get a 5xx.

The OpenAPI document is read from the running front door (``/openapi.json``, behind a token); every operation
gets ``max_examples`` generated requests, valid by the schema (positive) and, with ``negative``, ones the
schema forbids, all sent with a supervisor's token (the role that may call everything).
"""

from __future__ import annotations

from collections import Counter
from typing import Any

__all__ = ["fuzz_api"]


def _fuzz_operation(
    operation: Any,
    mode: Any,
    label: str,
    base_url: str,
    auth: dict[str, str],
    max_examples: int,
    seed: int,
    statuses: Counter[int],
    server_errors: list[dict[str, Any]],
    transport_errors: list[str],
) -> None:
    from hypothesis import HealthCheck, Phase, given, settings
    from hypothesis import seed as hypothesis_seed

    @hypothesis_seed(seed)
    @settings(
        max_examples=max_examples,
        deadline=None,
        database=None,
        phases=[Phase.explicit, Phase.generate],
        suppress_health_check=list(HealthCheck),
    )
    @given(case=operation.as_strategy(generation_mode=mode))
    def send(case: Any) -> None:
        try:
            response = case.call(base_url=base_url, headers=auth, timeout=30)
        except Exception as exc:  # the server closed the connection or did not answer
            transport_errors.append(f"{label}: {type(exc).__name__}: {exc}"[:300])
            return
        statuses[response.status_code] += 1
        if response.status_code >= 500:
            server_errors.append({"operation": label, "status": response.status_code, "body": response.text[:200]})

    send()


def fuzz_api(
    base_url: str, token: str, *, max_examples: int = 20, negative: bool = True, seed: int = 6
) -> dict[str, Any]:
    """Figures: operations, requests sent, status codes, the 5xx answers (method, path, status, body start)."""
    import httpx
    import schemathesis
    from hypothesis.errors import Unsatisfiable
    from schemathesis import GenerationMode

    auth = {"Authorization": f"Bearer {token}"}
    document = httpx.get(f"{base_url}/openapi.json", headers=auth, timeout=30.0).raise_for_status().json()
    schema = schemathesis.openapi.from_dict(document)
    statuses: Counter[int] = Counter()
    server_errors: list[dict[str, Any]] = []
    transport_errors: list[str] = []
    operations: list[str] = []
    ungenerated: list[str] = []
    generation_errors: list[str] = []
    modes = [GenerationMode.POSITIVE] + ([GenerationMode.NEGATIVE] if negative else [])
    for result in schema.get_all_operations():
        operation = result.ok()  # type: ignore[union-attr]
        label = f"{operation.method.upper()} {operation.path}"
        operations.append(label)
        for mode in modes:
            try:
                _fuzz_operation(
                    operation,
                    mode,
                    label,
                    base_url,
                    auth,
                    max_examples,
                    seed,
                    statuses,
                    server_errors,
                    transport_errors,
                )
            except Unsatisfiable:  # e.g. no parameters: nothing the schema forbids can be sent
                ungenerated.append(f"{label} ({mode.value})")
                continue
            except Exception as exc:  # a strategy that cannot generate for this operation
                generation_errors.append(f"{label} ({mode.value}): {type(exc).__name__}: {exc}"[:300])
    return {
        "operations": len(operations),
        "requests": sum(statuses.values()),
        "status_codes": {str(k): v for k, v in sorted(statuses.items())},
        "server_errors": len(server_errors),
        "server_error_examples": server_errors[:10],
        "transport_errors": len(transport_errors),
        "transport_error_examples": transport_errors[:10],
        "no_cases_possible": ungenerated,
        "generation_errors": generation_errors[:10],
        "max_examples_per_operation_and_mode": max_examples,
        "modes": [m.value for m in modes],
    }
