"""docs/model.md#9-expected-behaviour: the paper-default case self-organises on both backends."""

import numpy as np
import pytest

from dwknn_mj import make_config, simulate


@pytest.mark.slow
@pytest.mark.parametrize("backend", ["kinematic", "dynamic"])
def test_paper_default_case_aggregates_locally(backend):
    run = simulate(make_config(n=50, k=3, steps=2000, seed=1, backend=backend))
    m = run.metrics
    assert 0.45 < m["amde"][1] < 0.8  # starts around 0.6 m
    assert m["amde"][-1] < 0.06  # links settle near d0
    assert 0.12 < m["fw"][1] < 0.24 and 0.27 < m["fw"][-1] < 0.36
    late = m["fw"][1500:]
    assert np.ptp(late) < 0.03  # levels off
    assert np.all(m["fag"] < 0.2)  # many small aggregates, not one cluster
    assert m["clusters"][-1] > 1
