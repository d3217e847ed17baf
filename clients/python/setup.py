"""Build step of the SDK's compiled describe (metadata is in pyproject.toml).

``shapedb._cdescribe`` (shapedb/_cdescribe.c) wraps the C client's
``shapedb_describe``: the protocol sources of ``clients/c/src`` without the
transport (no libcurl, no msgpack-c). They are found in ``csrc/`` (an sdist
carries a copy there, made by the ``sdist`` command below), else in
``../c`` (this folder inside the repository).

The extension is optional. Without the C sources, or when compiling fails
(no compiler, no Python headers), the build warns and installs the package
without it; ``shapedb.geometry.describe`` then runs its numpy implementation
(``shapedb.describe_backend == "numpy"``). ``SHAPEDB_NO_EXTENSION=1`` skips
the extension on purpose.

The flags are the C client's (clients/c/CMakeLists.txt): C99, no
floating-point contraction (the occupancy must round like the numpy
reference), ``-fno-math-errno``. Symbols are hidden: the module exports its
init function only, so it never clashes with a ``libshapedb.so`` loaded in
the same process.
"""

import os
import shutil
import sys
import warnings

from setuptools import Extension, setup
from setuptools.command.build_ext import build_ext
from setuptools.command.sdist import sdist
from setuptools.errors import CCompilerError, CompileError, ExecError, LinkError, PlatformError

BUILD_ERRORS = (CCompilerError, CompileError, ExecError, LinkError, PlatformError, OSError)
"""What a missing compiler or a failed compile raises."""

HERE = os.path.dirname(os.path.abspath(__file__))
C_UNITS = ("ctx", "workspace", "mesh", "topology", "eig", "sampling", "frames", "grid", "descriptor")
"""The units of clients/c/src that shapedb_describe needs (no api.c, http.c, mpk.c, wire.c)."""
FLAGS = ["-std=c99", "-O3", "-ffp-contract=off", "-fno-math-errno", "-fvisibility=hidden", "-Wall", "-Wextra",
         "-Wno-missing-field-initializers"]


def c_root() -> str | None:
    """The folder holding ``src/`` and ``include/`` of the C client, or None."""
    for root in (os.path.join(HERE, "csrc"), os.path.join(HERE, "..", "c")):
        if all(os.path.isfile(os.path.join(root, "src", u + ".c")) for u in C_UNITS) \
                and os.path.isfile(os.path.join(root, "include", "shapedb.h")):
            return root
    return None


def extensions() -> list[Extension]:
    if os.environ.get("SHAPEDB_NO_EXTENSION") == "1":
        warnings.warn("SHAPEDB_NO_EXTENSION=1: shapedb is installed without its compiled describe", stacklevel=1)
        return []
    root = c_root()
    if root is None:
        warnings.warn("the C sources (clients/c/src) are not found: shapedb is installed without its compiled "
                      "describe and uses the numpy implementation", stacklevel=1)
        return []
    src, inc = os.path.relpath(os.path.join(root, "src"), HERE), os.path.relpath(os.path.join(root, "include"), HERE)
    headers = sorted(os.path.join(src, n) for n in os.listdir(os.path.join(HERE, src)) if n.endswith(".h"))
    return [Extension("shapedb._cdescribe",
                      sources=["shapedb/_cdescribe.c"] + [os.path.join(src, u + ".c") for u in C_UNITS],
                      include_dirs=[inc, src], depends=headers + [os.path.join(inc, "shapedb.h")],
                      define_macros=[("SHAPEDB_NO_TRANSPORT", "1")], extra_compile_args=FLAGS,
                      libraries=["m"])]


class OptionalBuildExt(build_ext):
    """build_ext that warns instead of failing: the SDK then runs its numpy describe."""

    def run(self) -> None:
        try:
            super().run()
        except BUILD_ERRORS as exc:  # no compiler at all
            self._skip(exc)

    def build_extension(self, ext: Extension) -> None:
        try:
            super().build_extension(ext)
        except BUILD_ERRORS as exc:  # a failed compile or link, a missing Python.h
            self._skip(exc)

    @staticmethod
    def _skip(exc: BaseException) -> None:
        msg = (f"shapedb's compiled describe could not be built ({type(exc).__name__}: {exc}); "
               "shapedb is installed without it and uses the numpy implementation")
        warnings.warn(msg, stacklevel=1)
        print("WARNING: " + msg, file=sys.stderr)


class SdistWithCSources(sdist):
    """sdist that carries the C sources the extension needs, under ``csrc/``."""

    def make_release_tree(self, base_dir: str, files: list[str]) -> None:
        # The manifest lists the extension's sources as ../c/src/*.c: they go to csrc/ instead.
        super().make_release_tree(base_dir, [f for f in files if not f.startswith("..")])
        root = c_root()
        if root is None:
            warnings.warn("the C sources are not found: the sdist builds without the compiled describe",
                          stacklevel=1)
            return
        units = {u + ".c" for u in C_UNITS}
        for sub in ("src", "include"):
            os.makedirs(os.path.join(base_dir, "csrc", sub), exist_ok=True)
            for name in sorted(os.listdir(os.path.join(root, sub))):
                if name.endswith(".h") or name in units:
                    shutil.copy2(os.path.join(root, sub, name), os.path.join(base_dir, "csrc", sub, name))


setup(ext_modules=extensions(), cmdclass={"build_ext": OptionalBuildExt, "sdist": SdistWithCSources})
