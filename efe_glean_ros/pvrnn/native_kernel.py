"""The tick loops of the window kernel as a small C library, compiled on first use.

Why: `tick_kernel.WindowKernel` runs a window as K ticks, each a matmul, a leak and a
logistic (backward: the transposed matmul and their derivatives). As torch calls from a
Python loop each tick pays for its dispatch, and the dense matmul multiplies the packed
matrices' structural zeros (a fifth of them). `native/window_ticks.c` runs all ticks of a
direction in one call, with a register-tiled product that skips the zero blocks and a
vectorised exp (`efe-glean bench plan` / `bench train` show the effect; docs/performance.md).

How: the C file ships with the package; on first use it is compiled with the machine's C
compiler (`$CC`, else `cc`) into a cache folder and loaded with ctypes. The library's name
carries a digest of the source, the flags, the compiler and the CPU, so a cache shared by
two machines, or an edited source, never loads a stale build. Nothing here is required:
without a compiler, on another device or dtype, or with `EFE_GLEAN_NATIVE=0`, the kernel
uses torch's calls and computes the same thing to float rounding (`available()` says why).
"""

from __future__ import annotations

import ctypes
import functools
import hashlib
import os
import platform
import re
import shutil
import subprocess
import tempfile
from dataclasses import dataclass, fields
from importlib import resources
from pathlib import Path

import torch

ENV_SWITCH = "EFE_GLEAN_NATIVE"  # "0" / "off" / "false": use torch's calls
ENV_CACHE = "EFE_GLEAN_CACHE"  # where the compiled library goes (default ~/.cache/efe_glean_ros)
SOURCE = "window_ticks.c"
# -fno-trapping-math lets gcc if-convert the exp's clamp, so the loops vectorise; the exp's
# rounding trick needs IEEE arithmetic, so no -ffast-math (see the C file)
FLAGS = ("-O3", "-march=native", "-fno-trapping-math", "-shared", "-fPIC", "-pthread")
LIBS = ("-lm",)  # after the source, where the linker still needs them
COMPILE_TIMEOUT_S = 120

_EXPORTED = re.compile(r"^void (\w+)\(([^)]*)\)", re.MULTILINE)


def _argtypes(source: str) -> dict[str, list]:
    """Each exported function's ctypes argument types, read from its C declaration (so the
    two can never disagree): pointers as void *, and the int64_t and float scalars."""
    scalars = {"int64_t": ctypes.c_int64, "float": ctypes.c_float}
    out = {}
    for name, params in _EXPORTED.findall(source):
        types = []
        for param in params.split(","):
            words = param.replace("*", " * ").split()
            types.append(ctypes.c_void_p if "*" in words else scalars[words[-2]])
        out[name] = types
    return out


@dataclass(frozen=True)
class NativeWindow:
    """The loaded library's functions (pointers as ints; their arguments are documented in
    the C file): `window_forward` runs every forward tick of a window, `window_backward`
    every backward tick; the `latent_*` four the latent units' elementwise work around
    them (posterior and z, the KL, the prior heads' gradients, the gradient of A), and
    `likelihood` the read-outs' −log p and its gradient."""

    window_forward: ctypes._CFuncPtr
    window_backward: ctypes._CFuncPtr
    latent_forward: ctypes._CFuncPtr
    latent_kl: ctypes._CFuncPtr
    latent_grad_prior: ctypes._CFuncPtr
    latent_grad_a: ctypes._CFuncPtr
    likelihood: ctypes._CFuncPtr


def enabled_by_environment() -> bool:
    """False when `EFE_GLEAN_NATIVE` says off."""
    return os.environ.get(ENV_SWITCH, "1").strip().lower() not in ("0", "off", "false", "no")


def cache_dir() -> Path:
    """`EFE_GLEAN_CACHE`, else `$XDG_CACHE_HOME/efe_glean_ros` or `~/.cache/efe_glean_ros`."""
    if os.environ.get(ENV_CACHE):
        return Path(os.environ[ENV_CACHE])
    base = os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache"
    return Path(base) / "efe_glean_ros"


def _cpu_signature() -> str:
    """The CPU's model and flags (what -march=native compiles for)."""
    try:
        info = Path("/proc/cpuinfo").read_text()
    except OSError:
        return platform.processor() or platform.machine()
    keep = [line for line in info.splitlines()
            if line.startswith(("model name", "flags", "Features", "CPU part"))]
    return "\n".join(sorted(set(keep)))


def _compiler() -> str | None:
    return shutil.which(os.environ.get("CC", "cc"))


def _build(source: str, compiler: str) -> Path:
    """Compile `source` into the cache (atomically: a half-written library is never loaded)."""
    version = subprocess.run([compiler, "--version"], capture_output=True, text=True,
                             timeout=30).stdout
    key = hashlib.sha256("\0".join((source, " ".join(FLAGS + LIBS), version,
                                    _cpu_signature())).encode()).hexdigest()[:16]
    folder = cache_dir()
    target = folder / f"{Path(SOURCE).stem}-{key}.so"
    if target.exists():
        return target
    folder.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(dir=folder) as tmp:
        src, out = Path(tmp) / SOURCE, Path(tmp) / target.name
        src.write_text(source)
        done = subprocess.run([compiler, *FLAGS, "-o", str(out), str(src), *LIBS],
                              capture_output=True, text=True, timeout=COMPILE_TIMEOUT_S)
        if done.returncode != 0:
            raise RuntimeError(f"{compiler} failed on {SOURCE}: {done.stderr.strip()[:500]}")
        os.replace(out, target)
    return target


@functools.lru_cache(maxsize=1)
def _load() -> tuple[NativeWindow | None, str]:
    if not enabled_by_environment():
        return None, f"{ENV_SWITCH}={os.environ.get(ENV_SWITCH)}"
    compiler = _compiler()
    if compiler is None:
        return None, f"no C compiler ({os.environ.get('CC', 'cc')}) on PATH"
    try:
        source = resources.files("efe_glean_ros.pvrnn").joinpath("native", SOURCE).read_text()
        path = _build(source, compiler)
        lib = ctypes.CDLL(str(path))
        argtypes = _argtypes(source)
        functions = {field.name: getattr(lib, field.name) for field in fields(NativeWindow)}
        for name, function in functions.items():
            function.argtypes, function.restype = argtypes[name], None
    except (OSError, AttributeError, KeyError, RuntimeError, subprocess.SubprocessError) as exc:
        return None, f"native kernel unavailable: {exc!r}"
    return NativeWindow(**functions), str(path)


_loop_threads = 1


def use_threads(threads: int) -> None:
    """Run the planner's and the trainer's arithmetic on `threads` threads (process-wide).

    With the native loops, they split the batch over `threads` threads and torch's own ops
    stay on one: those ops are small, and torch's OpenMP pool keeps spinning after each of
    them, taking a core from the loops (measured on 2 cores: an Exp. 3 forward + backward
    at 4.1 ms with both pools against 3.7 ms this way, 5.3 ms on one thread). Without them,
    torch gets the `threads` (and so would a kernel on another dtype or device).
    """
    global _loop_threads
    if threads < 1:
        raise ValueError(f"threads must be >= 1, got {threads}")
    if available() is not None:
        _loop_threads = threads
        torch.set_num_threads(1)
    else:
        _loop_threads = 1
        torch.set_num_threads(threads)


def loop_threads() -> int:
    """How many threads the native loops split a batch over (`use_threads`)."""
    return _loop_threads


def available() -> NativeWindow | None:
    """The compiled kernel, or None (then `status()` says why); built once per process."""
    return _load()[0]


def status() -> str:
    """'native' or 'torch', and the library's path or the reason it is not used."""
    tick, detail = _load()
    return f"{'native' if tick else 'torch'} ({detail})"
