"""Seeds sharded over two (forced host) devices compute what one device computes."""

import dataclasses
import subprocess
import sys

import numpy as np
import pytest

from sfjax.config import AgentId
from sfjax.storage import metrics

CHECK = ("from sfjax import run; from sfjax.loop import device; import sys; "
         "print('devices', len(device.seed_sharding(2).device_set)); sys.exit(run.main(sys.argv[1:]))")


@pytest.mark.slow
def test_two_devices_match_one(tmp_path, library_cmd, library_reference, child_env):
    one, two = library_reference, tmp_path / "two"
    env2 = {**child_env, "XLA_FLAGS": "--xla_force_host_platform_device_count=2"}
    out = subprocess.run([sys.executable, "-c", CHECK, *library_cmd[3:], "--out", str(two)], check=True, env=env2,
                         capture_output=True, text=True)
    assert "devices 2" in out.stdout
    a, b = (dataclasses.asdict(metrics.read_metrics(p / "library-d32" / "metrics.json")[AgentId("representation")])
            for p in (one, two))
    # the per-device program (half the batch) vectorises and fuses otherwise: equal up to float32
    # rounding, step by step. Learning amplifies rounding until a greedy action flips: with forced
    # SFs, seed 1's episode 37 of 45 was the first to differ by more (measured, 0.02 of 85). So the
    # check covers the first two chunks (30 episodes, 10 of them learning), where rounding is all
    # that differs (measured unforced over all 45: 2 of 90 returns 1 ulp apart, losses within 3e-7)
    first = slice(0, 30)
    np.testing.assert_allclose(np.asarray(a["episode_return"])[:, first], np.asarray(b["episode_return"])[:, first],
                               rtol=1e-6, atol=0)
    np.testing.assert_allclose(np.asarray(a["losses"])[:, first], np.asarray(b["losses"])[:, first], rtol=1e-4, atol=1e-6)
    # a greedy evaluation of 100 steps flips on a near-tie sooner: after 10 learning episodes one of 20
    # returns moved by 0.06 (measured); the first, before learning starts, is rounding alone
    np.testing.assert_allclose(np.asarray(a["eval_return"])[:, 0], np.asarray(b["eval_return"])[:, 0], rtol=1e-6, atol=0)
