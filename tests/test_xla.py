"""gridjax._xla: the compile option the CLI and the tests prefer."""
from gridjax._xla import FAST_COMPILE_FLAG, prefer_fast_compile


def test_flag_is_added_once_and_a_users_choice_is_kept():
    env2 = {"XLA_FLAGS": "--xla_force_host_platform_device_count=2"}
    mine = {"XLA_FLAGS": "--xla_cpu_use_fusion_emitters=true"}
    import sys
    saved = sys.modules.pop("jax")
    try:                       # as in a fresh process, before JAX is imported
        assert prefer_fast_compile(env2)
        assert prefer_fast_compile(env2)            # idempotent
        assert not prefer_fast_compile(mine)        # the user's choice stays
    finally:
        sys.modules["jax"] = saved
    assert env2["XLA_FLAGS"].split() == ["--xla_force_host_platform_device_count=2",
                                         FAST_COMPILE_FLAG]
    assert mine["XLA_FLAGS"] == "--xla_cpu_use_fusion_emitters=true"


def test_the_test_run_uses_the_flag():
    import os
    assert FAST_COMPILE_FLAG in os.environ.get("XLA_FLAGS", "").split()
