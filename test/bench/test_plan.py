"""`efe-glean bench plan`: the FLOP count from the model's shapes, and a tiny timed run."""

from __future__ import annotations

import json
import subprocess
import sys

from efe_glean_ros.bench.plan import flops_per_sample_step
from efe_glean_ros.pvrnn.config import preset


def test_flops_per_sample_step_counts_every_matmul_twice():
    # Exp. 3: layer 1 d80 z6 under layer 2 d20 z3, 12 channels read out from layer 1.
    layer1 = 80 * 80 + 80 * 6 + 80 * 20 + 2 * 6 * 80
    layer2 = 20 * 20 + 20 * 3 + 2 * 3 * 20
    forward = 2 * (layer1 + layer2 + 12 * 80)
    assert flops_per_sample_step(preset(3)) == 2 * forward  # + input gradients


def test_bench_plan_prints_its_figures_as_json():
    done = subprocess.run([sys.executable, "-m", "efe_glean_ros.cli", "bench", "plan",
                           "--exp", "2", "--samples", "3", "--iterations", "2", "--repeats",
                           "2", "--json"], capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    r = json.loads(done.stdout)
    for key in ("step_ms_median", "step_ms_p90", "gflops", "roofline_gflops", "samples",
                "iterations", "gflops_full", "roofline_share_full"):
        assert r[key] > 0, key
    assert r["samples"] == 3 and r["iterations"] == 2
    assert r["points"] == {"early": 2, "mid": 12, "full": 24}
    assert r["step_ms_p90"] >= r["step_ms_median"]
