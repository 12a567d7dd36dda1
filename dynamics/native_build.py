"""What the native libraries are built from: one table for the build (``setup.py``, at install)
and for the loader (``dynamics._native.load_library``, which checks that a library was built from
the sources beside it).

Each library is a setuptools ``Extension`` (a plain C shared library loaded through ctypes, with
no Python API) named ``<package>.<stem>``; ``build_info.c`` gives it ``mrs_source_hash()``, the
:func:`source_hash` of its sources at build time.
"""
from __future__ import annotations

import hashlib
from dataclasses import dataclass
from pathlib import Path

#: Flags of every native library: IEEE semantics (no fast math, no fused multiply-add), so that
#: a result does not depend on the optimiser; -O3 then only reorders independent operations.
CFLAGS = ("-O3", "-std=c99", "-fno-fast-math", "-ffp-contract=off")

BUILD_INFO = "dynamics/build_info.c"


@dataclass(frozen=True)
class NativeLib:
    package: str          # folder (and package) the library lives in
    stem: str             # file name without the extension suffix
    sources: tuple        # C files, relative to the package folder
    headers: tuple = ()   # headers they include (part of the hash)

    @property
    def name(self) -> str:
        return f"{self.package}.{self.stem}"


KERNELS = NativeLib("dynamics", "_kernels", ("kernels.c", "constrained.c", "reduced.c", "aba.c", "comm_step.c"), ("kernels.h", "spatial.h"))
RD2 = NativeLib("controller_service", "_rd2", ("rd2_kernel.c", "rd2_loop.c", "rd2_composite.c", "rd2_dob.c", "rd2_reference.c",
                                                   "rd2_acceleration.c", "rd2_predictor.c", "rd2_model_set.c"),
                ("rd2_internal.h", "rd2_linalg.h", "../dynamics/kernels.h"))
#: the orchestrator's FMU step in one call and the CSV formatting of its outputs (cosim/host_native.py)
HOST = NativeLib("cosim", "_host", ("fmu_call.c", "csv_format.c"))
#: the MAVLink 2 wire path of the link's per-period messages (interfaces/wire.py)
WIRE = NativeLib("interfaces", "_wire", ("wire.c",))
LIBRARIES = (KERNELS, RD2, HOST, WIRE)


def source_hash(lib: NativeLib, folder: Path) -> str:
    """SHA-256 (16 hex digits) of the library's sources and headers in ``folder`` and the flags."""
    h = hashlib.sha256(" ".join(CFLAGS).encode())
    for name in (*lib.sources, *lib.headers):
        h.update(name.encode() + b"\0" + (Path(folder) / name).read_bytes() + b"\0")
    return h.hexdigest()[:16]
