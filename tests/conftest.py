"""Suite-wide settings.

Hypothesis runs derandomized and without per-example deadlines: on a loaded 2-core CI machine a
deadline turns scheduling noise into failures, and a seeded run fails the same way every time.
"""

from __future__ import annotations

from hypothesis import HealthCheck, settings

settings.register_profile(
    "scanseg",
    deadline=None,
    derandomize=True,
    print_blob=True,
    suppress_health_check=[HealthCheck.too_slow],
)
settings.load_profile("scanseg")


def pytest_sessionstart(session: object) -> None:
    """Compile the segmenter's kernels (or load them from numba's cache) once, before any test
    runs: in a fresh checkout that takes tens of seconds, which no test's timeout should pay."""
    from segmenter import METHODS, warm

    warm(METHODS)
