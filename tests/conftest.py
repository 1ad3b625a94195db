"""Shared test set-up: CPU only, the persistent compilation cache, tiny compiled fixtures."""

import os
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
os.environ.setdefault("JAX_PLATFORMS", "cpu")
os.environ.setdefault("JAX_COMPILATION_CACHE_DIR", str(ROOT / ".jax_cache"))
# LLVM's backend optimisation off: the tests' programs are compile-bound (tiny shapes, one or
# two calls each), and -O0 cuts an MJX program's compile time by about a third; the suite took
# 13 min 52 s with XLA's default and 10 min 7 s with this on the same 2-core machine.
# Subprocesses (the CLI and bench tests) inherit it. Set XLA_FLAGS yourself to override.
os.environ.setdefault("XLA_FLAGS", "--xla_backend_optimization_level=0")
# the scripts the tests run (experiments/*.sh) call $PYTHON: this interpreter, with its packages,
# whether or not its virtualenv is activated
os.environ.setdefault("PYTHON", sys.executable)
sys.path.insert(0, str(ROOT))

import jax  # noqa: E402

jax.config.update("jax_compilation_cache_dir", os.environ["JAX_COMPILATION_CACHE_DIR"])
jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.5)


# ---- scheduling over the two xdist workers (pyproject: --dist loadgroup --no-loadscope-reorder)
import pytest  # noqa: E402

#: seconds per xdist group (a test file, or a test a file sends off on its own with
#: ``@pytest.mark.xdist_group(NAME)``) in a cold-cache run of the suite on a 2-core machine
#: shared with other jobs (≈ 3× CI's times; only their order matters): the heaviest groups are
#: handed out first, so that no worker starts a long group when the other is nearly done. The
#: first seven were measured (cli_benches: 330 s + 60 s for the finger-geometry bench's smoke
#: run, timed alone); the MJX task files and the trained-run video are estimates. A group
#: missing here counts as 0 s (the groups go last, by name).
GROUP_SECONDS = {
    "cli_uof": 660, "cli_hac": 350, "cli_benches": 390, "test_uof": 240, "test_reliability": 225,
    "test_cli": 220, "test_gam_pipeline": 190, "test_gam_physics": 160, "test_hooks_warp": 80,
    "test_gam_cli": 35, "test_physics_impl": 120,
    "render_video": 250, "test_stacking": 180, "test_chest": 220, "test_blocks": 250,
    "test_hook_manip": 150, "test_grasping": 150, "test_hooks": 120, "test_loop": 120,
}


def _group(item):
    mark = item.get_closest_marker("xdist_group")
    return mark.args[0] if mark.args else mark.kwargs.get("name", "default")


@pytest.hookimpl(trylast=True)
def pytest_collection_modifyitems(config, items):
    # a file's tests are one group (its module-scoped compiled fixtures are built once, on one
    # worker) unless a test names a group of its own
    for item in items:
        if item.get_closest_marker("xdist_group") is None:
            item.add_marker(pytest.mark.xdist_group(item.path.stem))
    # the heaviest groups first (a stable sort: a group's tests keep their order)
    items.sort(key=lambda item: (-GROUP_SECONDS.get(_group(item), 0.0), _group(item)))
