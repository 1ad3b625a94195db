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
