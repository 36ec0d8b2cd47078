"""The mesh sharded over 4 host devices gives the single-device results."""
import json
import os
import pathlib
import subprocess
import sys


def test_sharded_equals_single_device():
    flags = (os.environ.get("XLA_FLAGS", "") + " --xla_force_host_platform_device_count=4")
    env = dict(os.environ, XLA_FLAGS=flags.strip(), JAX_PLATFORMS="cpu")
    script = pathlib.Path(__file__).parent / "scripts" / "sharded_run.py"
    out = subprocess.run([sys.executable, str(script)], env=env, capture_output=True,
                         text=True, timeout=900)
    assert out.returncode == 0, out.stderr[-3000:]
    r = json.loads(out.stdout.strip().splitlines()[-1])
    assert r["harmonic_assembly"] < 1e-12 and r["adaptive_assembly"] < 1e-12
    assert "shard" in r["harmonic_sharded_kind"]
    assert r["block_jacobi_40"] < 1e-12
    assert r["converged"] and r["newton_converged"] < 1e-12
