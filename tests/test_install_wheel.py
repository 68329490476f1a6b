"""A pip-installed rig (a built wheel, not the source tree) works from an empty directory:
`rig init` writes the configuration tree the package carries, and the paper's validation
sequence runs on the simulated rig from there, its log in ./logs."""
import os
import shutil
import subprocess
import sys
import venv
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.slow
def test_a_wheel_install_runs_the_paper_validation_from_an_empty_directory(tmp_path):
    env_dir = tmp_path / "venv"
    # the dependencies come from this machine's site-packages; the rig itself is built
    # from the source tree as a wheel and installed into the environment (no -e)
    venv.EnvBuilder(system_site_packages=True, with_pip=False).create(env_dir)
    py = env_dir / "bin" / "python"
    src = tmp_path / "src"                   # a copy: the build leaves nothing in the tree
    shutil.copytree(ROOT, src, symlinks=True, ignore=shutil.ignore_patterns(
        ".git", "logs", "node_modules", "__pycache__", "*.mcap", "*.egg-info", "build"))
    env = {k: v for k, v in os.environ.items() if not k.startswith(("RIG_", "PYTHON"))}
    built = subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps",
                            "--no-build-isolation", "-q", "-w", str(tmp_path / "dist"),
                            str(src)], capture_output=True, text=True, env=env, timeout=300)
    assert built.returncode == 0, built.stderr
    wheel = next((tmp_path / "dist").glob("empact_rig-*.whl"))
    inst = subprocess.run([sys.executable, "-m", "pip", "install", "--no-deps", "-q",
                           "--target", str(env_dir / "lib" / "site"), str(wheel)],
                          capture_output=True, text=True, env=env, timeout=300)
    assert inst.returncode == 0, inst.stderr
    site = env_dir / "lib" / "site"
    env["PYTHONPATH"] = str(site)            # the installed copy, before everything else
    work = tmp_path / "empty"
    work.mkdir()
    run = lambda *a: subprocess.run([str(py), "-m", "rig.cli", *a], cwd=work, env=env,
                                    capture_output=True, text=True, timeout=900)
    where = subprocess.run([str(py), "-c", "import rig, plant; print(rig.__file__); "
                            "print(plant.__file__)"], cwd=work, env=env, capture_output=True,
                           text=True)
    assert all(line.startswith(str(site)) for line in where.stdout.split()), where.stdout
    init = run("init")
    assert init.returncode == 0, init.stderr
    assert (work / "configs" / "sequences" / "paper_validation.yaml").is_file()
    assert run("init").returncode == 2                    # never overwritten
    res = run("run", "configs/sequences/paper_validation.yaml", "--fast", "--quiet")
    assert res.returncode == 0, res.stdout + res.stderr
    assert "completed" in res.stdout
    logs = list((work / "logs").glob("paper_validation-*.mcap"))
    assert len(logs) == 1 and logs[0].stat().st_size > 1_000_000
