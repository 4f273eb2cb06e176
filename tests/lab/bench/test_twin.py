"""`aura bench twin` in its quick form: every figure the issue asks for is there and sensible."""

import math

from aura.lab.bench.twin import REPORTED, run


def test_quick_bench_reports_the_figures() -> None:
    result = run(quick=True, seed=2)
    for key in ("real_time_factor", "latency_p99_ms", "nominal_residual_rms", "reanchors_per_min", "dead_thruster"):
        assert key in result
    assert isinstance(result["real_time_factor"], float) and result["real_time_factor"] > 0
    nominal = result["nominal_residual_rms"]
    assert isinstance(nominal, dict) and set(nominal) == set(REPORTED)
    assert all(len(q) == 4 and all(math.isfinite(x) for x in q) for q in nominal.values())
    fault = result["dead_thruster"]
    assert isinstance(fault, dict)
    # The reference fault stands out of the nominal residual where ArduSub says it shows.
    assert (fault["ratio"]["servo1"] or 0.0) > 2.0  # None: no nominal residual to compare with
    assert (fault["ratio"]["yaw_rate"] or 0.0) > 2.0
    assert 5.0 <= float(result["reanchors_per_min"]) <= 10.0
