"""The Ray executor on test_study_runner's tiny study: the same files as the process pool (a local Ray
instance started here with 2 CPUs), and a driver killed with SIGKILL mid-study resumes to the same
files; without Ray, --executor ray exits 2 saying how to install it."""

import importlib.util
import os
import sys
import threading
import time

import pytest
from test_study_runner import SEED, files, kill_when, run_cli, straight, tiny_protocol  # noqa: F401 (straight: a fixture)

needs_ray = pytest.mark.skipif(importlib.util.find_spec("ray") is None,
                               reason="ray is not installed: pip install -e '.[test]' (or '.[ray]') to run these")


@pytest.fixture(scope="module")
def local_ray():
    """A local Ray instance with 2 CPUs for this module; run_study_on_ray uses it and leaves it running."""
    import ray

    ray.init(address="local", num_cpus=2, include_dashboard=False, log_to_driver=False, logging_level="ERROR",
             runtime_env={"env_vars": {"MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}})
    yield ray
    ray.shutdown()


@needs_ray
@pytest.mark.slow
def test_ray_gives_the_files_of_the_process_pool(straight, local_ray, tmp_path):  # noqa: F811
    out = tmp_path / "study"
    result = run_cli("study", "run", "--out", str(out), "--protocol", str(tiny_protocol(tmp_path)), "--seed", str(SEED),
                     "--jobs", "2", "--executor", "ray", "--yes")
    assert result.exit_code == 0, result.output
    assert "on Ray" in result.output
    assert files(out) == files(straight)


@needs_ray
@pytest.mark.slow
def test_a_ray_driver_killed_mid_study_resumes_to_the_files_of_a_straight_run(straight, local_ray, tmp_path):  # noqa: F811
    out = tmp_path / "study"
    cmd = [sys.executable, "-m", "study.cli", "study", "run", "--out", str(out), "--protocol",
           str(tiny_protocol(tmp_path)), "--seed", str(SEED), "--jobs", "2", "--executor", "ray", "--yes"]
    # its own session: the driver's local Ray (GCS, raylet; the workers follow the raylet) dies with it
    kill_when(cmd, lambda: list(out.glob("*/trials/T*.mcap")), timeout_s=600)
    assert len(list(out.glob("*/trials/T*.mcap"))) < 4  # killed mid-study
    result = run_cli("study", "resume", str(out), "--executor", "ray", "--jobs", "2", "--yes")
    assert result.exit_code == 0, result.output
    assert files(out) == files(straight)


@needs_ray
@pytest.mark.slow
def test_a_ray_worker_killed_mid_study_costs_only_its_trial_in_flight(straight, local_ray, tmp_path):  # noqa: F811
    import psutil

    out = tmp_path / "study"
    killed = []

    def kill_a_worker() -> None:  # a worker of this test's own Ray instance (a descendant of this process)
        deadline = time.monotonic() + 600
        while not list(out.glob("*/trials/T*.mcap")) and time.monotonic() < deadline:
            time.sleep(0.05)
        for proc in psutil.Process().children(recursive=True):
            if "_participant_task" in " ".join(proc.cmdline()):
                proc.kill()
                killed.append(proc.pid)
                return

    killer = threading.Thread(target=kill_a_worker, daemon=True)
    killer.start()
    result = run_cli("study", "run", "--out", str(out), "--protocol", str(tiny_protocol(tmp_path)), "--seed", str(SEED),
                     "--jobs", "2", "--executor", "ray", "--yes")
    killer.join()
    assert killed, "no worker was running a participant when the first trial was written"
    assert result.exit_code == 0, result.output
    assert files(out) == files(straight)


def test_executor_ray_without_ray_exits_2_saying_how_to_install_it(tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "ray", None)  # `import ray` raises ImportError
    out = tmp_path / "study"
    result = run_cli("study", "run", "--out", str(out), "--protocol", str(tiny_protocol(tmp_path)), "--executor", "ray",
                     "--yes")
    assert result.exit_code == 2, result.output
    assert "pip install -e '.[ray]'" in " ".join(result.output.split()), result.output
    assert not out.exists()


@pytest.mark.parametrize("args, named", [
    (("--executor", "dask"), "--executor 'dask' is not known"),
    (("--address", "10.0.0.1:6379"), "needs --executor ray"),
])
def test_bad_executor_options_exit_2(tmp_path, args, named):
    out = tmp_path / "study"
    result = run_cli("study", "run", "--out", str(out), "--protocol", str(tiny_protocol(tmp_path)), "--yes", *args)
    assert result.exit_code == 2 and named in " ".join(result.output.split()), result.output
    assert not out.exists()


@needs_ray
def test_executor_ray_needs_yes(tmp_path):
    result = run_cli("study", "run", "--out", str(tmp_path / "study"), "--protocol", str(tiny_protocol(tmp_path)),
                     "--executor", "ray")
    assert result.exit_code == 2 and "add --yes" in result.output, result.output
