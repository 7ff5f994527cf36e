"""A short soak (benchmarks/soak_queue.py): workers, compute processes and pools killed at random lose nothing."""

from __future__ import annotations

import importlib.util
import os
import sys
from pathlib import Path

import pytest

pytestmark = [pytest.mark.timeout(240), pytest.mark.skipif(not os.path.isdir("/proc"), reason="reads /proc")]


def _soak_module():
    path = Path(__file__).resolve().parents[2] / "benchmarks" / "soak_queue.py"
    spec = importlib.util.spec_from_file_location("soak_queue", path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # its dataclasses look themselves up there
    spec.loader.exec_module(module)
    return module


def test_short_soak_leaves_every_job_ready_or_failed_with_a_reason(tmp_path):
    soak = _soak_module()
    figures, recovery = soak.soak(tmp_path / "data", jobs=3, workers=2, seconds=12, busy=0, until="mesh",
                                  lease_s=2.0, seed=1)
    assert figures.problems == []
    assert figures.jobs == 3 and sum(figures.kills.values()) >= 1
