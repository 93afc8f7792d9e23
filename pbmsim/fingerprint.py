"""The platform a run was made on, and how two platforms differ.

Every log records this fingerprint, so that when a re-run's bits differ from a log's the report
can say whether the machines differ and in what. pbmsim's state path uses only correctly rounded
arithmetic in a fixed order, so its bits do not depend on the CPU; the fingerprint names what
could still change them: the CPU and the SIMD targets numpy dispatches to, the BLAS core (used by
scipy's Radau and BDF), and the versions of the libraries that compute.
"""

from __future__ import annotations

import functools
import json
import platform

#: Fields in the order reports list them, with their names in words.
FIELDS = {
    "machine": "architecture",
    "cpu": "CPU",
    "simd": "numpy SIMD targets",
    "blas": "BLAS core",
    "libc": "C library",
    "python": "Python",
    "numpy": "numpy",
    "scipy": "scipy",
    "numba": "numba",
}


def package_version(package: str) -> str:
    """The installed version of ``package``, or ``absent``."""
    from importlib import metadata  # imported here: only a run's log and --version ask

    try:
        return metadata.version(package)
    except metadata.PackageNotFoundError:
        return "absent"


def cpu_model() -> str:
    """The CPU model as the operating system names it."""
    try:
        with open("/proc/cpuinfo", encoding="utf-8", errors="replace") as info:
            for line in info:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


def _simd_targets() -> str:
    """The SIMD targets numpy was built to dispatch to that this CPU has (its baseline first)."""
    try:
        from numpy._core._multiarray_umath import __cpu_baseline__, __cpu_dispatch__, __cpu_features__
    except ImportError:
        return "unknown"
    found = [name for name in __cpu_dispatch__ if __cpu_features__.get(name)]
    return " ".join([*__cpu_baseline__, *found])


def _blas_core() -> str:
    """numpy's BLAS library and the kernel family it chose for this CPU."""
    try:
        import numpy  # noqa: F401 - loads the BLAS library that threadpoolctl then inspects
        from threadpoolctl import threadpool_info
    except ImportError:
        return "unknown"
    # numpy's own, whatever else is loaded (scipy may bring a second copy of OpenBLAS).
    libraries = sorted((lib for lib in threadpool_info() if lib.get("user_api") == "blas"),
                       key=lambda lib: ("numpy" not in str(lib.get("filepath", "")), str(lib.get("filepath", ""))))
    if not libraries:
        return "none"
    lib = libraries[0]
    return f"{lib.get('internal_api', '?')} {lib.get('version', '?')} {lib.get('architecture', '?')}"


def fingerprint() -> dict[str, str]:
    """This machine's fingerprint (see the module docstring); read once per process."""
    return dict(_read())


@functools.cache
def _read() -> dict[str, str]:
    libc, libc_version = platform.libc_ver()
    return {
        "machine": platform.machine(),
        "cpu": cpu_model(),
        "simd": _simd_targets(),
        "blas": _blas_core(),
        "libc": f"{libc} {libc_version}".strip() or "unknown",
        "python": platform.python_version(),
        "numpy": package_version("numpy"),
        "scipy": package_version("scipy"),
        "numba": package_version("numba"),
    }


def parse(text: str | None) -> dict[str, str] | None:
    """A fingerprint read back from a log's metadata; None when absent or not one."""
    if not text:
        return None
    try:
        value = json.loads(text)
    except (ValueError, RecursionError):
        return None
    if not isinstance(value, dict):
        return None
    return {key: str(value[key]) for key in FIELDS if isinstance(value.get(key), (str, int, float))}


def differences(theirs: dict[str, str] | None, ours: dict[str, str], *, labels=("log", "here")) -> list[str]:
    """One line per field in which two fingerprints differ, e.g.
    ``CPU: 'Intel Xeon' (log) vs 'AMD EPYC' (here)``; a single line when ``theirs`` is unknown."""
    if theirs is None:
        return [f"the {labels[0]} records no platform fingerprint"]
    lines = []
    for key, words in FIELDS.items():
        a, b = theirs.get(key, "unknown"), ours.get(key, "unknown")
        if a != b:
            lines.append(f"{words}: {a!r} ({labels[0]}) vs {b!r} ({labels[1]})")
    return lines


def summary(theirs: dict[str, str] | None, ours: dict[str, str], *, labels=("log", "here")) -> str:
    """``the platforms are the same`` or ``the platforms differ: …`` (one line)."""
    lines = differences(theirs, ours, labels=labels)
    if not lines:
        return "the platforms are the same"
    return "the platforms differ: " + "; ".join(lines)
