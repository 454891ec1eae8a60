"""``cornersim generate`` at scale: bytes back to the driver, clusters, kills, locks and limits.

Every test runs the real renderer and sensor (the CLI ones as real subprocesses) at small
image sizes: 64 x 64 at 0.5 mm (a 32 mm field holds the polygon at tilts up to 40 degrees).
"""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from _dataset_helpers import config_from, tree_bytes

from cornersim.dataset import layout
from cornersim.dataset.generate import MAX_SAMPLES, generate
from cornersim.dataset.lock import LOCK_NAME, folder_lock

TINY_TOML = (
    'name = "tiny"\nseed = 5\nsamples = 3\n[render]\nwidth_px = 64\nheight_px = 64\n'
    'pixel_mm = 0.5\n[poses]\ntheta_max_deg = 40.0\n[optics]\nmodel = "ideal"\n'
)
# The geometric image (ideal optics): these tests are about the engines and the files.
TINY = {"name": "tiny", "seed": 5, "samples": 3,
        "render": {"width_px": 64, "height_px": 64, "pixel_mm": 0.5},
        "poses": {"theta_max_deg": 40.0}, "optics": {"model": "ideal"}}


def tiny_config(**changes):
    return config_from(TINY, **changes)



def cli(*args, timeout=120, **kwargs):
    return subprocess.run([sys.executable, "-m", "cornersim", "generate", *args],
                          capture_output=True, text=True, timeout=timeout, **kwargs)


def one_line_error(res, needle):
    assert res.returncode == 2, res.stderr
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and needle in lines[0], res.stderr


def descendants_alive(session: int) -> list[int]:
    """Pids of live (not zombie) processes in the session ``session``."""
    alive = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            stat = (entry / "stat").read_text()
        except OSError:
            continue
        fields = stat[stat.rindex(")") + 2:].split()  # state, ppid, pgrp, session, ...
        if int(fields[3]) == session and fields[0] != "Z":
            alive.append(int(entry.name))
    return alive


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    root = tmp_path_factory.mktemp("ref") / "ds"
    generate(tiny_config(), root, show_progress=False)
    return root


@pytest.fixture()
def tiny_toml(tmp_path):
    path = tmp_path / "tiny.toml"
    path.write_text(TINY_TOML)
    return path


def test_task_returns_the_bytes_the_driver_writes(reference, tmp_path):
    """The task computes and encodes; one writer puts the same bytes on disk, labels last."""
    from cornersim.dataset.task import compute_sample, resolve_dataset_sensor, write_sample

    config = tiny_config()
    sensor = resolve_dataset_sensor(config)
    out = tmp_path / "written"
    for i in range(3):
        result = compute_sample(config, i, sensor)
        names = list(result["files"])
        assert names[-1] == layout.label_name(i)
        assert set(names) == {layout.linear_name(i), layout.image_name(i),
                              layout.label_name(i), f"{layout.PREVIEWS}/{layout.stem(i)}.png"}
        for name, data in result["files"].items():
            assert data == (reference / name).read_bytes(), name
        assert set(result["timing_s"]) == {"render", "sense", "encode"}
        write_sample(out, result["files"])
    assert tree_bytes(out) == {k: v for k, v in tree_bytes(reference).items()
                               if k.split("/")[0] in (layout.IMAGES, layout.LINEAR,
                                                      layout.LABELS, layout.PREVIEWS)}
    assert not list(out.rglob(".tmp-*"))


def test_two_workers_return_bytes(reference, tmp_path):
    out = tmp_path / "two"
    info = generate(tiny_config(), out, workers=2, show_progress=False)
    assert tree_bytes(out) == tree_bytes(reference)
    assert info["run"]["nodes"] == 1 and info["run"]["stage_s"]["write"] > 0


@pytest.mark.slow  # Ray's cluster start-up alone is tens of seconds
def test_ray_multi_node_cluster_equals_local(reference, tmp_path):
    """Two Ray nodes of one CPU each: tasks run on both, the driver alone writes (~15 s)."""
    ray = pytest.importorskip("ray")
    from ray.cluster_utils import Cluster

    # Both nodes run on this machine (Ray binds them to its own address).
    cluster = Cluster(initialize_head=True, head_node_args={"num_cpus": 1})
    try:
        cluster.add_node(num_cpus=1)
        cluster.wait_for_nodes()
        out = tmp_path / "ray"
        info = generate(tiny_config(), out, n=4, workers=2, engine="ray",
                        address=cluster.address, show_progress=False)
        assert not ray.is_initialized()  # the engine disconnects what it connected
    finally:
        cluster.shutdown()
    assert info["run"]["nodes"] == 2  # two tasks in flight on two 1-CPU nodes
    local = tmp_path / "local"
    generate(tiny_config(), local, n=4, show_progress=False)
    assert tree_bytes(out) == tree_bytes(local)


@pytest.mark.slow  # waits out Ray's connection timeout
def test_unreachable_ray_cluster_is_one_line(tiny_toml, tmp_path):
    pytest.importorskip("ray")
    out = tmp_path / "never"
    t0 = time.monotonic()
    res = cli(str(tiny_toml), "--out", str(out), "--engine", "ray", "--address", "127.0.0.1:1",
              timeout=90)
    one_line_error(res, "cannot reach the Ray cluster at 127.0.0.1:1")
    assert time.monotonic() - t0 < 60  # Ray alone retries for minutes
    assert not out.exists()
    res = cli(str(tiny_toml), "--out", str(out), "--engine", "ray", "--address", "nowhere")
    one_line_error(res, "HOST:PORT")


def test_resume_refuses_a_changed_sensor_file(tmp_path):
    sensor = tmp_path / "cam.toml"
    sensor.write_text('base = "default"\n')
    config = tmp_path / "cfg.toml"
    config.write_text(TINY_TOML + f'[sensor]\npreset = "{sensor}"\n')
    out = tmp_path / "ds"
    res = cli(str(config), "--out", str(out), "-n", "2", "--quiet")
    assert res.returncode == 0, res.stderr
    record = json.loads((out / layout.CONFIG_JSON).read_text())
    assert len(record["inputs"]["sensor.preset"]["sha256"]) == 64
    before = tree_bytes(out)
    res = cli(str(config), "--out", str(out), "--resume", "--quiet")
    assert res.returncode == 0, res.stderr  # same content: resumes (nothing to make)
    sensor.write_text('base = "lowcost8"\n')  # 8-bit now: samples would mix bit depths
    res = cli(str(config), "--out", str(out), "--resume", "--quiet")
    one_line_error(res, f"another sensor.preset file: the content of {sensor} changed")
    assert tree_bytes(out) == before


@pytest.mark.slow  # the same refusal as the sensor-file test, through the nuisance path
def test_resume_refuses_a_changed_nuisance_sensor_file(tmp_path):
    # The same rule for a sensor file named by a per-sample nuisance (was: not hashed, so a
    # resume mixed 12-bit and 10-bit samples silently).
    sensor = tmp_path / "cam.toml"
    sensor.write_text('base = "default"\n')
    config = tmp_path / "cfg.toml"
    config.write_text(TINY_TOML + f'[nuisance]\nsensor_preset = {{choice = ["{sensor}", '
                      '"default"]}\n')
    out = tmp_path / "ds"
    res = cli(str(config), "--out", str(out), "-n", "2", "--quiet")
    assert res.returncode == 0, res.stderr
    record = json.loads((out / layout.CONFIG_JSON).read_text())
    assert len(record["inputs"]["nuisance.sensor_preset.choice[0]"]["sha256"]) == 64
    before = tree_bytes(out)
    sensor.write_text('base = "lowcost8"\n')
    res = cli(str(config), "--out", str(out), "--resume", "--quiet")
    one_line_error(res, "another nuisance.sensor_preset.choice[0] file")
    assert tree_bytes(out) == before


def test_workers_die_with_a_killed_parent(tiny_toml, tmp_path):
    out = tmp_path / "killed"
    proc = subprocess.Popen(
        [sys.executable, "-m", "cornersim", "generate", str(tiny_toml), "--out", str(out),
         "-n", "200", "--workers", "2", "--quiet"],
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    try:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and not layout.label_path(out, 0).exists():
            time.sleep(0.02)
        assert layout.label_path(out, 0).exists(), "the run never got going"
        assert len(descendants_alive(proc.pid)) >= 3  # the driver, its workers, the tracker
        os.kill(proc.pid, signal.SIGKILL)  # the driver only, as `kill -9 PID` does
        proc.wait()
        deadline = time.monotonic() + 5.0
        while time.monotonic() < deadline and descendants_alive(proc.pid):
            time.sleep(0.05)
        assert descendants_alive(proc.pid) == []
    finally:
        for pid in descendants_alive(proc.pid):
            os.kill(pid, signal.SIGKILL)
    assert not layout.label_path(out, 199).exists()  # it was killed mid-way


@pytest.mark.slow  # four generate processes
def test_one_writer_per_folder_and_stale_locks_are_taken_over(tiny_toml, tmp_path, reference):
    out = tmp_path / "ds"
    cmd = [str(tiny_toml), "--out", str(out), "--quiet"]
    out.mkdir()
    with folder_lock(out):
        for extra in ([], ["--resume"]):
            res = cli(*cmd, *extra)
            one_line_error(res, f"{out} is being written by pid {os.getpid()}")
        assert (out / LOCK_NAME).read_text().strip() == str(os.getpid())
    assert list(out.iterdir()) == []  # the lock file goes with its owner
    # A lock file left by a killed run is stale: the next run takes it over.
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    (out / LOCK_NAME).write_text(f"{dead.pid}\n")
    res = cli(*cmd, "--resume")
    assert res.returncode == 0, res.stderr
    assert not (out / LOCK_NAME).exists()
    assert tree_bytes(out) == tree_bytes(reference)


def test_a_running_generate_locks_out_a_resume(tiny_toml, tmp_path):
    out = tmp_path / "busy"
    first = subprocess.Popen(
        [sys.executable, "-m", "cornersim", "generate", str(tiny_toml), "--out", str(out),
         "-n", "200", "--quiet"],
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and not layout.label_path(out, 0).exists():
            time.sleep(0.02)
        res = cli(str(tiny_toml), "--out", str(out), "--resume", "--quiet")
        one_line_error(res, f"is being written by pid {first.pid}")
        assert first.poll() is None  # the first run goes on unharmed
    finally:
        first.kill()
        first.wait()


def test_sample_count_beyond_the_maximum_is_refused(tiny_toml, tmp_path):
    out = tmp_path / "huge"
    t0 = time.monotonic()
    res = cli(str(tiny_toml), "--out", str(out), "-n", "10000000000000", timeout=60)
    one_line_error(res, f"-n must be at most {MAX_SAMPLES}")
    assert time.monotonic() - t0 < 30 and not out.exists()
    huge = tmp_path / "huge.toml"
    huge.write_text(TINY_TOML.replace("samples = 3", "samples = 10000000000000"))
    res = cli(str(huge), "--out", str(out), timeout=60)
    one_line_error(res, "sample count must be at most")
    assert not out.exists()


def test_resume_with_another_count_is_refused(tiny_toml, tmp_path):
    out = tmp_path / "ds"
    res = cli(str(tiny_toml), "--out", str(out), "-n", "2", "--quiet")
    assert res.returncode == 0, res.stderr
    before = tree_bytes(out)
    for n in ("1", "5"):
        res = cli(str(tiny_toml), "--out", str(out), "--resume", "-n", n, "--quiet")
        one_line_error(res, f"{out} holds a dataset of 2 samples (2 made)")
        assert "-n 2" in res.stderr
    assert tree_bytes(out) == before
    res = cli(str(tiny_toml), "--out", str(out), "--resume", "--quiet")  # config says 3
    assert res.returncode == 0 and "2 samples" in res.stdout, res.stderr
    (out / layout.CONFIG_JSON).write_text('{"config": {}, "samples": 3, "inputs": [1]}\n')
    res = cli(str(tiny_toml), "--out", str(out), "--resume", "--quiet")
    one_line_error(res, "is not a cornersim config record")
