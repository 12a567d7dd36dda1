"""Native libraries of mrs-cosim, built at install by setuptools (``pip install .`` or
``pip install -e .``): the dynamics kernels and the compiled control law, as plain C shared
libraries loaded through ctypes (the table is dynamics/native_build.py). Everything else is
in pyproject.toml."""
import sys
from pathlib import Path

from setuptools import Extension, setup
from setuptools.command.build_ext import build_ext

ROOT = Path(__file__).resolve().parent
sys.path.insert(0, str(ROOT))
from dynamics import native_build as nb  # noqa: E402  (a plain module: no package side effects)


class BuildNative(build_ext):
    """build_ext with one clear message when there is no working C compiler."""

    def build_extension(self, ext):
        try:
            super().build_extension(ext)
        except Exception as exc:  # CompileError, ExecError (no compiler), LinkError
            raise SystemExit(
                f"error: mrs-cosim needs a C compiler to build its native library {ext.name} "
                f"({', '.join(ext.sources)}): {exc}. Install gcc (or set CC) and run pip install again."
            ) from None

    def get_export_symbols(self, ext):
        return []  # plain C libraries: no PyInit_ function


def extension(lib: nb.NativeLib) -> Extension:
    folder = ROOT / lib.package
    return Extension(
        lib.name,
        sources=[f"{lib.package}/{s}" for s in lib.sources] + [nb.BUILD_INFO],
        depends=[f"{lib.package}/{h}" for h in lib.headers] + ["dynamics/native_build.py"],
        define_macros=[("MRS_SOURCE_HASH", f'"{nb.source_hash(lib, folder)}"')],
        extra_compile_args=list(nb.CFLAGS),
        libraries=["m"],
    )


setup(ext_modules=[extension(lib) for lib in nb.LIBRARIES], cmdclass={"build_ext": BuildNative})
