"""What decides floating-point results besides the code and the library versions: the CPU's
instruction set as numpy and OpenBLAS use it, and the C library.

The same code, versions and seed give other numbers on another kind of CPU: numpy's ufuncs and
OpenBLAS pick their kernels by the instruction set (an Intel Xeon with AVX-512 runs OpenBLAS's
SkylakeX kernels, an AMD EPYC with AVX2 its Haswell ones), which changes the last bits, and a
non-convex fit can end in another optimum (``docs/protocol.md``). Every row records the
``platform`` it was computed on (:mod:`dsbench.run.isolation`), provenance files count their rows
per platform, and a rows-only archive names the platform it was exported on.
"""

from __future__ import annotations

import platform
from functools import lru_cache

__all__ = ["float_platform", "UNRECORDED_PLATFORM"]

#: the platform of rows (or an archive) from before rows carried theirs
UNRECORDED_PLATFORM = "not recorded"

#: numpy's SIMD targets, highest first: the first one this CPU has names its level
_SIMD_LEVELS = ("AVX512_SPR", "AVX512_ICL", "AVX512_CLX", "AVX512_SKX", "AVX512F", "AVX2", "AVX",
                "SSE42", "SVE", "ASIMD", "NEON", "VSX4", "VSX3", "VSX2", "VX")


def _simd_level() -> str:
    try:
        from numpy._core._multiarray_umath import __cpu_features__ as features
    except ImportError:  # numpy < 2
        from numpy.core._multiarray_umath import __cpu_features__ as features
    return next((f for f in _SIMD_LEVELS if features.get(f)), "baseline")


def _blas_cores() -> str:
    """The BLAS libraries loaded in this process and the kernels they chose (threadpoolctl,
    which scikit-learn brings)."""
    from threadpoolctl import threadpool_info

    found = sorted({f"{i['internal_api']}-{i.get('architecture') or '?'}" for i in threadpool_info()
                    if i.get("user_api") == "blas"})
    return "+".join(found) or "no-blas-loaded"


@lru_cache(maxsize=1)
def float_platform() -> str:
    """One string for what decides the floating-point path here, e.g.
    ``x86_64 AVX2 openblas-Haswell glibc-2.36``."""
    import numpy  # noqa: F401  (its BLAS is then loaded, so threadpoolctl sees it)

    libc = "-".join(x for x in platform.libc_ver() if x) or "libc-?"
    return " ".join((platform.machine() or "?", _simd_level(), _blas_cores(), libc))
