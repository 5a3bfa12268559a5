"""Seeds sharded over two (forced host) devices compute what one device computes."""

import json
import subprocess
import sys

import numpy as np
import pytest

CHECK = ("from sfjax import device, run; import sys; "
         "print('devices', len(device.seed_sharding(2).device_set)); sys.exit(run.main(sys.argv[1:]))")


@pytest.mark.slow
def test_two_devices_match_one(tmp_path, library_cmd, library_reference, child_env):
    one, two = library_reference, tmp_path / "two"
    env2 = {**child_env, "XLA_FLAGS": "--xla_force_host_platform_device_count=2"}
    out = subprocess.run([sys.executable, "-c", CHECK, *library_cmd[3:], "--out", str(two)], check=True, env=env2,
                         capture_output=True, text=True)
    assert "devices 2" in out.stdout
    a, b = (json.loads((p / "library-d32" / "metrics.json").read_text())["representation"] for p in (one, two))
    # the per-device program (half the batch) vectorises and fuses otherwise: equal up to float32
    # rounding (measured: 2 of 90 episode returns 1 ulp apart, losses within 3e-7 relative)
    np.testing.assert_allclose(a["episode_return"], b["episode_return"], rtol=1e-6, atol=0)
    np.testing.assert_allclose(a["losses"], b["losses"], rtol=1e-4, atol=1e-6)
    np.testing.assert_allclose(a["eval_return"], b["eval_return"], atol=0.05)
