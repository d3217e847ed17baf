"""The SDK's build (clients/python/setup.py): the compiled describe is optional and its sdist is self-contained.

Each build runs in temporary folders: the installed package is left alone.
"""

import os
import subprocess
import sys
import tarfile

SDK = os.path.join(os.path.dirname(__file__), "..", "..", "clients", "python")
UNITS = ("ctx", "workspace", "mesh", "topology", "eig", "sampling", "frames", "grid", "descriptor")


def _setup(tmp_path, *args, **env):
    return subprocess.run([sys.executable, "setup.py", *args], cwd=SDK, capture_output=True, text=True,
                          env={**os.environ, **env}, timeout=300)


def _built(folder):
    return [n for _, _, names in os.walk(folder) for n in names if n.startswith("_cdescribe") and n.endswith(".so")]


def test_no_compiler_builds_without_the_extension(tmp_path):
    r = _setup(tmp_path, "build_ext", "--build-lib", str(tmp_path / "lib"), "--build-temp", str(tmp_path / "tmp"),
               CC="/nonexistent/cc")
    assert r.returncode == 0, r.stderr
    assert "compiled describe could not be built" in r.stderr
    assert "numpy implementation" in r.stderr
    assert not _built(tmp_path)


def test_extension_can_be_skipped(tmp_path):
    r = _setup(tmp_path, "build_ext", "--build-lib", str(tmp_path / "lib"), "--build-temp", str(tmp_path / "tmp"),
               SHAPEDB_NO_EXTENSION="1")
    assert r.returncode == 0, r.stderr
    assert "SHAPEDB_NO_EXTENSION=1" in r.stderr
    assert not _built(tmp_path)


def test_sdist_carries_the_c_sources(tmp_path):
    r = _setup(tmp_path, "-q", "egg_info", "--egg-base", str(tmp_path), "sdist", "-d", str(tmp_path / "dist"))
    assert r.returncode == 0, r.stderr
    (archive,) = os.listdir(tmp_path / "dist")
    with tarfile.open(tmp_path / "dist" / archive) as tar:
        names = {n.split("/", 1)[1] for n in tar.getnames() if "/" in n}
    assert {f"csrc/src/{u}.c" for u in UNITS} <= names
    assert "csrc/include/shapedb.h" in names and "csrc/src/tolerances.h" in names
    assert "shapedb/_cdescribe.c" in names and "setup.py" in names
    assert not any(n.startswith("..") or "/../" in n for n in names)
    assert "csrc/src/http.c" not in names  # the transport stays out


def test_build_from_the_sdist_alone(tmp_path):
    # Unpacked away from the repository, the sdist finds its sources in csrc/ and compiles them.
    r = _setup(tmp_path, "-q", "egg_info", "--egg-base", str(tmp_path), "sdist", "-d", str(tmp_path / "dist"))
    assert r.returncode == 0, r.stderr
    (archive,) = os.listdir(tmp_path / "dist")
    with tarfile.open(tmp_path / "dist" / archive) as tar:
        tar.extractall(tmp_path / "src", filter="data")
    (root,) = os.listdir(tmp_path / "src")
    r = subprocess.run([sys.executable, "setup.py", "-q", "build_ext", "--build-lib", str(tmp_path / "lib"),
                        "--build-temp", str(tmp_path / "tmp")], cwd=tmp_path / "src" / root, capture_output=True,
                       text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    assert "could not be built" not in r.stderr
    assert len(_built(tmp_path / "lib")) == 1
