"""The built wheel: what a non-editable install gets (the shipped model, the licence, the metadata)."""

import re
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def wheel(tmp_path_factory):
    out = tmp_path_factory.mktemp("wheel")
    # No build isolation: the test environment's setuptools builds it (no download); the build's own
    # messages are checked for warnings.
    res = subprocess.run([sys.executable, "-m", "pip", "wheel", str(REPO), "--no-deps", "--no-build-isolation",
                          "-w", str(out)], capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr[-2000:]
    build_messages = "\n".join(line for line in (res.stdout + res.stderr).splitlines()
                               if "is ignored: it is neither a file nor a directory" not in line)  # pip's own index config
    (path,) = out.glob("lanegraph-*.whl")
    return path, build_messages


def test_the_wheel_carries_the_shipped_model_the_licence_and_spdx_metadata(wheel):
    import lanegraph

    path, messages = wheel
    assert not re.search(r"(?i)warning|deprecat", messages), messages
    names = zipfile.ZipFile(path).namelist()
    for name in ("lanegraph/shipped/synthetic.json", "lanegraph/shipped/synthetic.safetensors",
                 "lanegraph/experiments/demo.py"):
        assert name in names, name
    meta_name = next(n for n in names if n.endswith(".dist-info/METADATA"))
    meta = zipfile.ZipFile(path).read(meta_name).decode()
    assert re.search(r"^License-Expression: Apache-2.0$", meta, re.M)
    assert re.search(r"^License-File: LICENSE$", meta, re.M) and any(n.endswith("licenses/LICENSE") for n in names)
    assert re.search(rf"^Version: {re.escape(lanegraph.__version__)}$", meta, re.M)
    assert path.name.startswith(f"lanegraph-{lanegraph.__version__}-")
    # Nothing of the repository that is not the package: no tests, configs, runs or records.
    assert not [n for n in names if n.startswith(("tests/", "configs/", "runs/", "results/"))]


def test_the_licence_is_the_apache_2_text_and_the_readme_names_this_release():
    import lanegraph

    text = (REPO / "LICENSE").read_text(encoding="utf-8")
    assert "Apache License" in text and "Version 2.0, January 2004" in text and "END OF TERMS AND CONDITIONS" in text
    major_minor = ".".join(lanegraph.__version__.split(".")[:2])
    assert f"Release {major_minor}" in (REPO / "README.md").read_text(encoding="utf-8")
