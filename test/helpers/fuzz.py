"""Shared pieces of the fuzz tests (this module holds no tests).

``fuzz(n)`` is the hypothesis settings of one fuzz test: ``n`` examples in the default
run, derandomized (the suite is reproducible, no example database is written). For a
deeper, random search set ``UAV_RL_FUZZ=<factor>``, e.g.

    UAV_RL_FUZZ=50 .venv/bin/python -m pytest -q test/test_fuzz_loaders.py test/integration/test_fuzz_nodes.py

which multiplies every example count by 50 and draws fresh examples each run (a failure
prints the ``@reproduce_failure`` blob to replay it).
"""

import os

from hypothesis import HealthCheck, settings
from hypothesis import strategies as st

_FACTOR = os.environ.get('UAV_RL_FUZZ', '').strip()


def fuzz(examples: int, deadline_ms: int = 5000) -> settings:
    """Settings for one fuzz test: ``examples`` examples (times UAV_RL_FUZZ when set).

    The deadline is per example: an input that makes a loader or callback spin for
    seconds is a failure, not a slow test. (pytest-timeout catches a true hang.)
    """
    deep = bool(_FACTOR)
    n = max(1, int(examples * float(_FACTOR))) if deep else examples
    return settings(max_examples=n, deadline=deadline_ms, database=None, derandomize=not deep,
                    print_blob=True,
                    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large,
                                           HealthCheck.function_scoped_fixture])


# Every double, and the ones that break code most often, more often.
NASTY_FLOATS = st.sampled_from([0.0, -0.0, 1e-320, -1e-320, 1e308, -1e308, 1.7976931348623157e308,
                                float('nan'), float('inf'), float('-inf'), 2.0**53, 2.0**63,
                                2.0**64, -1.0, 0.5, 1.0, 2.0, 3.0])
ANY_FLOAT = st.one_of(st.floats(allow_nan=True, allow_infinity=True), NASTY_FLOATS)
NASTY_INTS = st.sampled_from([0, -1, 1, 2, 2**31 - 1, 2**31, 2**32, 2**53 + 1, 2**63 - 1, 2**63,
                              2**64, 10**30, 10**400, -(10**400)])

# JSON/YAML-like values: what a parser can hand a loader.
SCALARS = st.one_of(st.none(), st.booleans(), st.integers(), NASTY_INTS, ANY_FLOAT,
                    st.text(max_size=12))
JSONISH = st.recursive(SCALARS, lambda inner: st.one_of(
    st.lists(inner, max_size=4), st.dictionaries(st.text(max_size=10), inner, max_size=4)),
    max_leaves=12)
