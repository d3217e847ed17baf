"""The service image without a Docker engine: run docker/image-steps.sh in a temporary venv.

The venv sees the project venv's third-party packages through a ``.pth`` path
line (nothing is downloaded), and the script runs with ``INSTALL=path``: the
same staged copy of the SDK and the server package (``pyproject.toml``,
``service/``, ``clients/python/``, no ``builder/``) is put on the venv's path
instead of being pip-installed, since building wheels offline needs a build
backend this environment lacks (setuptools 65 without ``wheel``). The
script's own check then imports ``service.app`` and fails if any builder
module (builder, skfem, pytetwild, coacd, dask) is imported or if
``builder`` is importable at all.
"""

from __future__ import annotations

import os
import subprocess
import sys
import sysconfig
from pathlib import Path

import pytest
import yaml

REPO = Path(__file__).resolve().parents[2]
DOCKER = REPO / "docker"


def test_image_steps_service_only_install(tmp_path):
    venv = tmp_path / "venv"
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(venv)], check=True, timeout=120)
    site = next(venv.glob("lib/python*/site-packages"))
    (site / "_project_deps.pth").write_text(sysconfig.get_paths()["purelib"] + "\n")
    env = dict(os.environ, INSTALL="path")
    env.pop("PYTHONPATH", None)
    done = subprocess.run(["sh", str(DOCKER / "image-steps.sh"), str(REPO), str(venv)], env=env, cwd=tmp_path,
                          capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stdout + done.stderr
    assert "service-only install OK" in done.stdout
    installed = Path(done.stdout.split("service-only install OK:")[1].strip())
    assert str(installed).startswith(str(venv)), installed  # the installed copy, not the checkout


def test_dockerfile_service_stage():
    text = (DOCKER / "Dockerfile").read_text()
    stages = {}
    current = None
    for line in text.splitlines():
        if line.startswith("FROM "):
            current = line.split(" AS ")[-1].strip()
            stages[current] = []
        elif current:
            stages[current].append(line)
    service = "\n".join(stages["service"])
    install = "\n".join(stages["service-build"])
    assert list(stages)[-1] == "service"  # the default target
    assert "image-steps.sh" in install and "[builder]" not in install + service
    assert "USER shapedb" in service and "uid 10001" in "\n".join(stages["base"])
    assert "HEALTHCHECK" in service and "/healthz" in service
    assert "VOLUME /data" in service


def test_compose_has_service_and_one_shot_builder():
    spec = yaml.safe_load((DOCKER / "compose.yaml").read_text())
    svc, job = spec["services"]["service"], spec["services"]["build-db"]
    assert job["build"]["target"] == "builder" and job["restart"] == "no"
    assert svc["build"]["target"] == "service"
    assert svc["depends_on"]["build-db"]["condition"] == "service_completed_successfully"
    vol = "shapedb-data:/data"
    assert vol in svc["volumes"] and vol in job["volumes"] and "shapedb-data" in spec["volumes"]
    assert "/data/demo" in job["command"] and "/data/demo" in svc["command"]


@pytest.mark.parametrize("heavy", ["builder", "skfem", "pytetwild", "coacd"])
def test_service_imports_no_builder_module(heavy):
    code = ("import service.app, sys; "
            f"assert not any(m.split('.')[0] == {heavy!r} for m in sys.modules), sorted(sys.modules)")
    subprocess.run([sys.executable, "-c", code], check=True, cwd=REPO, timeout=120)
