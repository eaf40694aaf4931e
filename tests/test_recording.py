"""The Rerun recording, read back with Rerun's tools: `rerun rrd verify` and its dataframe API."""

from __future__ import annotations

import contextlib
import dataclasses
import os
import subprocess
import sys
import time
from pathlib import Path

import mujoco
import numpy as np
import pytest
import rerun as rr
import rerun.chunk as rc

from wam_mic.errors import InputError
from wam_mic.experiments.metrics import AXES
from wam_mic.review import entities, geometry, recording
from wam_mic.review.viewer import rerun_executable, viewer_environment


def _write(result, tmp_path_factory, name: str) -> Path:
    return recording.write_recording(result, tmp_path_factory.mktemp("rec") / f"{name}.rrd")


@pytest.fixture(scope="module")
def unit_mass(short_run, tmp_path_factory):
    """The unit-mass transport, whole (0.6 s of wall time), and its recording."""
    result = short_run("transport_unit_mass")
    return result, _write(result, tmp_path_factory, "unit_mass")


@pytest.fixture(scope="module")
def wam(short_run, tmp_path_factory):
    """1 s of the WAM transport, and its recording."""
    result = short_run("transport", duration=1.0)
    return result, _write(result, tmp_path_factory, "wam")


def _store(path: Path) -> rc.ChunkStore:
    return rc.RrdReader(path).stream().collect()


def _entities(store: rc.ChunkStore) -> set[str]:
    return {column.entity_path for column in store.schema().component_columns()}


def _series(store: rc.ChunkStore, entity: str, component: str) -> tuple[np.ndarray, np.ndarray]:
    """(sim_time [s], values (rows, ...)) of one component, through the dataframe API."""
    table = store.reader(index=entities.TIMELINE, contents=entity).to_arrow_table()
    values = table.column(f"{entity}:{component}").to_pylist()
    keep = [i for i, v in enumerate(values) if v is not None]
    time = table.column(entities.TIMELINE).cast("int64").to_numpy()[keep] * 1e-9
    return time, np.array([values[i] for i in keep], dtype=float)


def test_rrd_verify_accepts_both_recordings(unit_mass, wam):
    for _, path in (unit_mass, wam):
        done = subprocess.run(
            [str(rerun_executable()), "rrd", "verify", str(path)],
            env=viewer_environment(),
            capture_output=True,
            text=True,
            timeout=60,
        )
        assert done.returncode == 0, done.stderr
        assert "verified without error" in done.stdout + done.stderr


def test_the_file_holds_a_recording_and_its_blueprint(unit_mass):
    reader = rc.RrdReader(unit_mass[1])
    assert len(reader.recordings()) == 1
    assert len(reader.blueprints()) == 1


def test_unit_mass_entities(unit_mass):
    logged = _entities(_store(unit_mass[1]))
    expected = {
        entities.EE_ACTUAL,
        entities.EE_DESIRED,
        entities.HAND,
        entities.STIFFNESS_ELLIPSOID,
        entities.ENERGY,
        entities.STIFFNESS,
        entities.DAMPING,
        entities.VARIANCE_POSITION,
        entities.VARIANCE_VELOCITY,
        entities.ERROR_POSITION,
        entities.ERROR_VELOCITY,
        entities.PROBES,
        entities.SUMMARY,
        f"{entities.PATHS}/actual",
        f"{entities.PATHS}/desired",
        f"{entities.PATHS}/hand",
        f"{entities.DEMONSTRATIONS}/demo0/ee",
    }
    assert expected <= {e.lstrip("/") for e in logged}
    # No robot in a unit-mass run, no torques, and no force: the scenario does not perturb.
    assert not any(e.startswith(f"/{entities.BODIES}") for e in logged)
    assert f"/{entities.JOINT_TORQUE}" not in logged
    assert f"/{entities.PERTURBATION}" not in logged


def test_time_range_covers_the_run(unit_mass):
    result, path = unit_mass
    time, _ = _series(_store(path), f"/{entities.ENERGY}", "Scalars:scalars")
    duration = result.log.time[-1] - result.log.time[0]
    assert time[0] == pytest.approx(0.0, abs=1e-9)
    assert time[-1] == pytest.approx(duration, abs=1e-9)
    # 100 Hz by default: one sample per 10 ms, plus a few exact extremes.
    assert len(time) >= round(100 * duration)
    assert np.all(np.diff(time) > 0.0)


def test_logged_gains_peak_exactly_at_the_summary(unit_mass):
    result, path = unit_mass
    store = _store(path)
    gains = result.summary["gains"]
    _, k_P = _series(store, f"/{entities.STIFFNESS}", "Scalars:scalars")
    _, k_V = _series(store, f"/{entities.DAMPING}", "Scalars:scalars")
    for i, axis in enumerate(AXES):
        assert k_P[:, i].max() == pytest.approx(gains["max_stiffness"][axis], rel=1e-12)
        assert k_V[:, i].max() == pytest.approx(gains["max_damping"][axis], rel=1e-12)


def test_logged_series_are_the_log_at_the_logged_ticks(unit_mass):
    result, path = unit_mass
    log = result.log
    store = _store(path)
    ticks = recording.logged_ticks(log)
    time, energy = _series(store, f"/{entities.ENERGY}", "Scalars:scalars")
    np.testing.assert_allclose(time, log.time[ticks] - log.time[0], atol=1e-9)
    np.testing.assert_allclose(energy, log.command.energy[ticks], rtol=1e-12)
    _, error = _series(store, f"/{entities.ERROR_POSITION}", "Scalars:scalars")
    np.testing.assert_allclose(error, log.x[ticks] - log.command.x_des[ticks], rtol=1e-12)
    _, ee = _series(store, f"/{entities.EE_ACTUAL}", "Points3D:positions")
    np.testing.assert_allclose(ee.reshape(-1, 3), log.x[ticks], rtol=1e-6)  # float32 in Rerun


def test_logged_ticks_include_the_grid_the_peaks_and_the_pulse_edges(short_run):
    result = short_run("perturbation", plant="pointmass")
    log = result.log
    ticks = recording.logged_ticks(log, rate=50.0)
    assert ticks[0] == 0 and ticks[-1] == len(log) - 1
    assert set(round(t / log.time[1]) for t in np.arange(0.0, 1.0, 0.02)) <= set(ticks)
    k_P = np.diagonal(log.command.K_P, axis1=1, axis2=2)
    assert set(np.argmax(k_P, axis=0)) <= set(ticks)
    active = np.any(log.f_ext != 0.0, axis=1)
    on = np.flatnonzero(np.diff(active.astype(int)) == 1) + 1
    off = np.flatnonzero(np.diff(active.astype(int)) == -1) + 1
    assert len(on) == len(off) == len(result.scenario.perturbations)
    # Each pulse's first and last active tick and the first tick after it.
    assert set(on) | set(off - 1) | set(off) <= set(ticks)


@pytest.mark.parametrize("rate", [0.0, -1.0, float("nan"), float("inf"), "100"])
def test_a_bad_rate_is_refused(unit_mass, tmp_path, rate):
    with pytest.raises(InputError, match="rate"):
        recording.write_recording(unit_mass[0], tmp_path / "bad.rrd", rate=rate)
    assert not list(tmp_path.iterdir())


def test_rerun_turned_off_is_an_error_not_a_missing_file(unit_mass, tmp_path, monkeypatch):
    monkeypatch.setenv("RERUN", "off")
    with pytest.raises(InputError, match="RERUN=off"):
        recording.write_recording(unit_mass[0], tmp_path / "sub" / "off.rrd")
    assert not list(tmp_path.iterdir())


def test_the_rate_sets_the_sampling(unit_mass, tmp_path):
    result, _ = unit_mass
    path = recording.write_recording(result, tmp_path / "sparse.rrd", rate=10.0)
    time, _ = _series(_store(path), f"/{entities.ENERGY}", "Scalars:scalars")
    duration = result.log.time[-1] - result.log.time[0]
    assert round(10 * duration) <= len(time) <= round(10 * duration) + 12


def test_stiffness_ellipsoid_axes_are_the_eigenvectors():
    rng = np.random.default_rng(0)
    A = rng.normal(size=(20, 3, 3))
    K_P = A @ np.swapaxes(A, 1, 2) + 0.1 * np.eye(3)
    half_sizes, quaternions = recording.stiffness_ellipsoids(K_P)
    from scipy.spatial.transform import Rotation

    V = Rotation.from_quat(quaternions).as_matrix()
    rebuilt = V @ (half_sizes[:, :, None] / entities.STIFFNESS_SCALE * np.swapaxes(V, 1, 2))
    np.testing.assert_allclose(rebuilt, K_P, atol=1e-9)


def test_recorded_ellipsoid_matches_the_stiffness(unit_mass):
    result, path = unit_mass
    ticks = recording.logged_ticks(result.log)
    _, half = _series(_store(path), f"/{entities.STIFFNESS_ELLIPSOID}", "Ellipsoids3D:half_sizes")
    k_P = np.linalg.eigvalsh(result.log.command.K_P[ticks])
    np.testing.assert_allclose(
        np.sort(half.reshape(-1, 3), axis=1), entities.STIFFNESS_SCALE * k_P, rtol=1e-5
    )


def test_wam_recording_has_the_robot_scene_and_torques(wam):
    _, path = wam
    logged = {e.lstrip("/") for e in _entities(_store(path))}
    bodies = {e.split("/")[2] for e in logged if e.startswith(entities.BODIES + "/")}
    links = {f"wam_link{i}" for i in range(1, 8)}
    assert links | {"wam_base", "pedestal", "table", "bag", "hand", "world"} <= bodies
    assert any(b.startswith("human_") for b in bodies)
    assert {entities.JOINT_TORQUE, entities.JOINT_TORQUE_RATIO} <= logged
    # Each link carries at least one geom of its own, logged in the link's frame.
    for link in links:
        assert any(e.startswith(f"{entities.BODIES}/{link}/") for e in logged)


def test_wam_recording_shows_the_humans_force_as_a_plot_and_an_arrow_at_the_hand(wam):
    result, path = wam
    log, store = result.log, _store(path)
    ticks = recording.logged_ticks(log)
    _, force = _series(store, f"/{entities.HUMAN_FORCE}", "Scalars:scalars")
    np.testing.assert_array_equal(force.reshape(-1, 3), log.human_force[ticks])
    _, deviation = _series(store, f"/{entities.HAND_DEVIATION}", "Scalars:scalars")
    np.testing.assert_allclose(deviation.reshape(-1, 3), (log.hand_grip - log.hand)[ticks])
    _, vectors = _series(store, f"/{entities.HUMAN_FORCE_ARROW}", "Arrows3D:vectors")
    np.testing.assert_allclose(
        vectors.reshape(-1, 3), entities.HUMAN_FORCE_SCALE * log.human_force[ticks], rtol=1e-6
    )
    _, origins = _series(store, f"/{entities.HUMAN_FORCE_ARROW}", "Arrows3D:origins")
    np.testing.assert_allclose(origins.reshape(-1, 3), log.hand_grip[ticks], atol=1e-6)


def test_wam_body_poses_replay_the_log(wam):
    result, path = wam
    log = result.log
    store = _store(path)
    ticks = recording.logged_ticks(log)
    _, bag = _series(store, f"/{entities.BODIES}/bag", "Transform3D:translation")
    origin = recording.run_scene(result).task_frame_origin
    np.testing.assert_allclose(bag.reshape(-1, 3), log.bag_pose[ticks, :3] + origin, atol=1e-6)
    # The flange's site is fixed in link7: its logged pose puts it where the log's x says.
    _, p_link7 = _series(store, f"/{entities.BODIES}/wam_link7", "Transform3D:translation")
    _, q_link7 = _series(store, f"/{entities.BODIES}/wam_link7", "Transform3D:quaternion")
    scene = recording.run_scene(result)
    site = scene.model.site_pos[scene.ee_site_id]
    from scipy.spatial.transform import Rotation

    p_ee = p_link7.reshape(-1, 3) + Rotation.from_quat(q_link7.reshape(-1, 4)).apply(site)
    np.testing.assert_allclose(p_ee - origin, log.x[ticks], atol=1e-5)


def test_wam_torque_ratio_stays_within_the_limits(wam):
    result, path = wam
    _, ratio = _series(_store(path), f"/{entities.JOINT_TORQUE_RATIO}", "Scalars:scalars")
    _, tau = _series(_store(path), f"/{entities.JOINT_TORQUE}", "Scalars:scalars")
    assert ratio.shape[1] == 7
    assert np.all(np.abs(ratio) <= 1.0 + 1e-9)
    np.testing.assert_allclose(ratio * result.log.tau_max, tau, rtol=1e-12)


@pytest.mark.parametrize("run_name", ["wam", "perturbation"])
def test_blocks_change_the_chunks_not_the_data(run_name, wam, short_run, tmp_path, monkeypatch):
    """The per-tick data sent in blocks of a few ticks read back, entity by entity and
    component by component, exactly as sent in one block: the WAM's bodies, torques and
    passivity; the perturbed run's arrows, which blocks without a push send empty."""
    result = wam[0] if run_name == "wam" else short_run("perturbation", plant="pointmass")
    block = 7  # divides neither run's logged ticks: the last block is short
    monkeypatch.setattr(recording, "BLOCK_TICKS", block)
    small = recording.write_recording(result, tmp_path / "small.rrd")
    monkeypatch.setattr(recording, "BLOCK_TICKS", len(result.log))
    whole = recording.write_recording(result, tmp_path / "whole.rrd")

    ticks = recording.logged_ticks(result.log)
    assert len(ticks) % block
    temporal = {}
    for chunk in rc.RrdReader(small).stream().to_chunks():
        if not chunk.is_static:
            temporal.setdefault(chunk.entity_path, []).append(chunk.num_rows)
    assert f"/{entities.ENERGY}" in temporal
    for entity, rows in temporal.items():
        assert sum(rows) == len(ticks) and max(rows) <= block, entity

    stores = _store(small), _store(whole)
    columns = [
        {(c.entity_path, c.name, c.is_static) for c in store.schema().component_columns()}
        for store in stores
    ]
    assert columns[0] == columns[1]
    names = {name for _, name, _ in columns[0]}
    assert f"/{entities.PASSIVITY}:Scalars:scalars" in names
    if run_name == "wam":
        assert f"/{entities.BODIES}/wam_link7:Transform3D:quaternion" in names
    else:
        assert f"/{entities.PERTURBATION}:Arrows3D:vectors" in names
    for entity, name, static in sorted(columns[0]):
        if name == "property:RecordingInfo:start_time":
            continue  # each file's own time of creation
        small_table, whole_table = (
            store.reader(index=None if static else entities.TIMELINE, contents=entity)
            .to_arrow_table()
            .sort_by(entities.TIMELINE)
            .select([entities.TIMELINE, name])
            for store in stores
        )
        assert small_table.num_rows == (1 if static else len(ticks)), name
        assert small_table.equals(whole_table), name


def test_perturbation_arrow_appears_only_while_the_force_acts(short_run, tmp_path):
    result = short_run("perturbation", plant="pointmass")
    path = recording.write_recording(result, tmp_path / "pert.rrd")
    table = (
        _store(path)
        .reader(index=entities.TIMELINE, contents=f"/{entities.PERTURBATION}")
        .to_arrow_table()
    )
    vectors = table.column(f"/{entities.PERTURBATION}:Arrows3D:vectors").to_pylist()
    time = table.column(entities.TIMELINE).cast("int64").to_numpy() * 1e-9
    shown = np.array([bool(v) for v in vectors])
    force = result.log.f_ext[recording.logged_ticks(result.log)]
    np.testing.assert_array_equal(shown, np.any(force != 0.0, axis=1))
    arrows = np.array([v[0] for v in vectors if v])
    f = next(p.force for p in result.scenario.perturbations)
    np.testing.assert_allclose(arrows, entities.FORCE_SCALE * np.tile(f, (len(arrows), 1)))
    starts = [p.start for p in result.scenario.perturbations]
    assert time[shown].min() == pytest.approx(min(starts), abs=1e-3)


def test_recording_starts_no_viewer_and_touches_no_rerun_state(unit_mass, tmp_path):
    # In a fresh process whose Rerun config and data folders are empty: writing a recording
    # must leave only the .rrd, and Rerun no config or analytics files (a viewer or the
    # analytics pipeline would create them).
    import pickle

    code = (
        "import pickle, sys; from wam_mic.review import write_recording;"
        "write_recording(pickle.load(open(sys.argv[1], 'rb')), sys.argv[2])"
    )
    blob = tmp_path / "result.pkl"
    blob.write_bytes(pickle.dumps(unit_mass[0]))
    out = tmp_path / "sub" / "run.rrd"
    env = {k: v for k, v in os.environ.items() if k != "CI"}
    env.update(RERUN="on", XDG_CONFIG_HOME=str(tmp_path / "config"))
    env.update(XDG_DATA_HOME=str(tmp_path / "data"), XDG_CACHE_HOME=str(tmp_path / "cache"))
    done = subprocess.run(
        [sys.executable, "-c", code, str(blob), str(out)],
        env=env,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert done.returncode == 0, done.stderr
    assert sorted(p.name for p in out.parent.iterdir()) == ["run.rrd"]
    for folder in ("config", "data"):
        assert not (tmp_path / folder / "rerun").exists(), folder


_MJCF = """
<mujoco>
  <asset>
    <texture name="t" type="2d" builtin="checker" rgb1="1 0 0" rgb2="0 0 1" width="8" height="8"/>
    <material name="checker" texture="t"/>
    <material name="green" rgba="0 1 0 1"/>
    <mesh name="tet" vertex="0 0 0  1 0 0  0 1 0  0 0 1"/>
  </asset>
  <worldbody>
    <geom name="floor" type="plane" size="2 3 0.1" material="checker"/>
    <body name="ns/link" pos="0 0 1">
      <joint type="hinge"/>
      <geom type="box" size="0.1 0.2 0.3" material="green"/>
      <geom name="own" type="sphere" size="0.1" rgba="1 0 0 1" material="green"/>
      <geom type="capsule" size="0.05 0.2"/>
      <geom type="cylinder" size="0.05 0.2"/>
      <geom type="ellipsoid" size="0.1 0.2 0.3"/>
      <geom type="mesh" mesh="tet"/>
      <geom type="box" size="0.1 0.1 0.1" group="3"/>
      <geom type="box" size="0.1 0.1 0.1" rgba="1 1 1 0"/>
      <body name="child"><geom type="sphere" size="0.01"/></body>
    </body>
  </worldbody>
</mujoco>
"""


def test_geoms_become_rerun_archetypes():
    model = mujoco.MjModel.from_xml_string(_MJCF)
    geoms = geometry.visible_geoms(model)
    kinds = [type(g.shape) for g in geoms]
    assert kinds == [
        rr.Mesh3D,  # the plane
        rr.Boxes3D,
        rr.Ellipsoids3D,
        rr.Capsules3D,
        rr.Cylinders3D,
        rr.Ellipsoids3D,
        rr.Mesh3D,
        rr.Ellipsoids3D,  # the child's sphere
    ], "the group-3 and the transparent box are not drawn"
    assert [g.path for g in geoms][:3] == ["floor", "geom1", "own"]
    assert geometry.body_entity(model, 1) == "ns_link"
    np.testing.assert_array_equal(geometry.moving_bodies(model), [False, True, True])


def test_geom_colours_follow_mujoco():
    model = mujoco.MjModel.from_xml_string(_MJCF)
    np.testing.assert_allclose(geometry.geom_rgba(model, 1), [0, 1, 0, 1])  # material's
    np.testing.assert_allclose(geometry.geom_rgba(model, 2), [1, 0, 0, 1])  # own rgba wins
    # A red and blue checker is, on average, half red and half blue.
    np.testing.assert_allclose(geometry.geom_rgba(model, 0), [0.5, 0.0, 0.5, 1.0], atol=0.01)


def test_capsule_is_centred_as_in_mujoco():
    model = mujoco.MjModel.from_xml_string(_MJCF)
    capsule = next(g for g in geometry.visible_geoms(model) if isinstance(g.shape, rr.Capsules3D))
    lengths = capsule.shape.lengths.as_arrow_array().to_pylist()
    translations = capsule.shape.translations.as_arrow_array().to_pylist()
    assert lengths == pytest.approx([0.4])
    assert translations[0] == pytest.approx([0.0, 0.0, -0.2])


def test_vertex_normals_point_outwards():
    vertices = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]], dtype=float)
    faces = np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]])
    normals = geometry.vertex_normals(vertices, faces)
    np.testing.assert_allclose(np.linalg.norm(normals, axis=1), 1.0)
    centroid = vertices.mean(axis=0)
    assert np.all(np.sum(normals * (vertices - centroid), axis=1) > 0.0)


def _imageio_ffmpeg():
    try:
        import imageio_ffmpeg
    except ImportError:
        if os.environ.get("CI", "").lower() in ("1", "true", "yes"):
            raise
        pytest.skip("imageio-ffmpeg is not installed (the optional dependency 'video')")
    return imageio_ffmpeg


def test_video_of_a_wam_run_is_an_mp4_and_logged_frames(wam, tmp_path):
    imageio_ffmpeg = _imageio_ffmpeg()
    from wam_mic.review import video as video_module

    result, _ = wam
    clip = video_module.write_video(result, tmp_path / "side.mp4", fps=10.0, width=320, height=240)
    duration = result.log.time[-1] - result.log.time[0]
    assert len(clip.times) == len(clip.frames_jpeg) == round(10 * duration) + 1
    frames, seconds = imageio_ffmpeg.count_frames_and_secs(str(clip.path))
    assert frames == len(clip.times)
    assert seconds == pytest.approx(len(clip.times) / 10.0, abs=0.15)
    reader = imageio_ffmpeg.read_frames(str(clip.path))
    meta = next(reader)
    assert tuple(meta["size"]) == (320, 240)
    first = np.frombuffer(next(reader), dtype=np.uint8).reshape(240, 320, 3)
    reader.close()
    assert first.std() > 10.0, "the frame shows a scene, not a flat colour"

    path = recording.write_recording(result, tmp_path / "with_video.rrd", video=clip)
    entity = f"/{entities.VIDEO}"
    table = _store(path).reader(index=entities.TIMELINE, contents=entity).to_arrow_table()
    blobs = table.column(f"{entity}:EncodedImage:blob").to_pylist()
    time = table.column(entities.TIMELINE).cast("int64").to_numpy() * 1e-9
    np.testing.assert_allclose(time, clip.times, atol=1e-9)
    assert len(blobs) == len(clip.times)
    first = blobs[0][0] if isinstance(blobs[0], list) and len(blobs[0]) == 1 else blobs[0]
    assert bytes(first) == clip.frames_jpeg[0]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["side.mp4", "with_video.rrd"]


def test_video_needs_a_wam_run(unit_mass, tmp_path):
    from wam_mic.review.video import write_video

    with pytest.raises(InputError, match="unit-mass"):
        write_video(unit_mass[0], tmp_path / "none.mp4")
    assert not list(tmp_path.iterdir())


@contextlib.contextmanager
def grpc_server(tmp_path: Path):
    """A headless stand-in for a viewer: Rerun's gRPC server on loopback, saving what it
    receives; yields ``(url, saved_path)``."""
    from wam_mic.review.viewer import free_port

    port = free_port()
    saved = tmp_path / "received.rrd"
    arguments = ["--serve-grpc", "--bind", "127.0.0.1", "--port", str(port), "--save", str(saved)]
    server = subprocess.Popen(
        [str(rerun_executable()), *arguments],
        env=viewer_environment(),
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    try:
        deadline = time.monotonic() + 20.0
        while not _listening(port) and time.monotonic() < deadline:
            time.sleep(0.05)
        yield f"rerun+http://127.0.0.1:{port}/proxy", saved
    finally:
        server.terminate()
        server.wait(timeout=10)


def received_entities(saved: Path, until, timeout: float = 30.0) -> set[str]:
    """The entities in the server's file once ``until(entities)`` holds (or the timeout)."""
    deadline = time.monotonic() + timeout
    received: set[str] = set()
    while not until(received) and time.monotonic() < deadline:
        time.sleep(0.2)
        if saved.is_file() and saved.stat().st_size > 0:
            try:
                received = _entities(_store(saved))
            except Exception:  # the server is mid-write; read again
                received = set()
    return received


@pytest.mark.filterwarnings("ignore:RRD file has no footer")  # read while the server writes
def test_stream_sends_the_same_recording_to_a_viewer(unit_mass, tmp_path):
    from wam_mic.review import stream

    with grpc_server(tmp_path) as (url, saved):
        assert stream(unit_mass[0], url=url) is None
        sent = _entities(_store(unit_mass[1]))
        assert received_entities(saved, lambda got: got == sent) == sent


def _listening(port: int) -> bool:
    import socket

    try:
        with socket.create_connection(("127.0.0.1", port), timeout=0.2):
            return True
    except OSError:
        return False


def test_view_serves_a_recording_to_browsers_and_stops(unit_mass):
    import urllib.request

    from wam_mic.review import view

    with pytest.raises(InputError, match="no such recording"):
        view(unit_mass[1].with_name("missing.rrd"))
    viewer = view(unit_mass[1], web=True, wait=False)
    try:
        assert viewer.web_url.startswith("http://127.0.0.1:")
        assert "url=rerun%2Bhttp%3A%2F%2F127.0.0.1%3A" in viewer.web_url
        with urllib.request.urlopen(viewer.web_url, timeout=10) as page:
            assert page.status == 200 and b"<html" in page.read().lower()
    finally:
        viewer.close()
    assert viewer.process.poll() is not None


def test_video_frames_go_in_bounded_chunks(wam, tmp_path, monkeypatch):
    _imageio_ffmpeg()
    from wam_mic.review import video as video_module

    result, _ = wam
    clip = video_module.write_video(result, tmp_path / "v.mp4", fps=20.0, width=320, height=240)
    limit = 3 * max(len(frame) for frame in clip.frames_jpeg)
    monkeypatch.setattr(recording, "CHUNK_BYTES", limit)
    path = recording.write_recording(result, tmp_path / "v.rrd", video=clip)
    rows = [
        chunk.num_rows
        for chunk in rc.RrdReader(path).stream().to_chunks()
        if chunk.entity_path == f"/{entities.VIDEO}"
    ]
    assert sum(rows) == len(clip.times)
    assert len(rows) >= len(clip.times) // 3 and max(rows) <= 3


@pytest.mark.filterwarnings("ignore:RRD file has no footer")  # read while the server writes
def test_live_stream_sends_the_wam_run_while_it_simulates(tmp_path):
    """``--spawn`` on a WAM run: the physics loop's monitor sends poses, EE and gains as it
    goes, under the full recording's entity paths, at the monitor's rate."""
    from wam_mic.experiments import load_scenario, run
    from wam_mic.review.live import LiveStream

    with grpc_server(tmp_path) as (url, saved):
        live = LiveStream(url, name="transport", rate=20.0)
        scenario = dataclasses.replace(load_scenario("transport"), duration=0.5)
        result = run(scenario, monitor=live)
        live.close()
        expected = {
            f"/{path}"
            for path in (
                entities.EE_ACTUAL,
                entities.EE_DESIRED,
                entities.HAND,
                entities.STIFFNESS,
                entities.STIFFNESS_ELLIPSOID,
                f"{entities.BODIES}/wam_link7",
            )
        }
        assert expected <= received_entities(saved, lambda got: expected <= got)
        times, stiffness = _series(_store(saved), f"/{entities.STIFFNESS}", "Scalars:scalars")
    np.testing.assert_allclose(times, np.arange(0.0, 0.5 + 1e-9, 0.05), atol=1e-9)
    logged = np.diagonal(result.log.command.K_P[::50], axis1=1, axis2=2)
    np.testing.assert_allclose(np.reshape(stiffness, logged.shape), logged)


def test_the_injected_energy_is_recorded_as_its_running_integral(wam):
    result, path = wam
    time, values = _series(_store(path), f"/{entities.PASSIVITY}", "Scalars:scalars")
    ticks = recording.logged_ticks(result.log)
    np.testing.assert_allclose(time, result.log.time[ticks] - result.log.time[0], atol=1e-9)
    dt = result.log.time[1] - result.log.time[0]
    injected = np.cumsum(np.clip(result.injected_power, 0.0, None)) * dt
    np.testing.assert_allclose(values.reshape(-1), injected[ticks], rtol=1e-12, atol=1e-15)
    assert injected[-1] == pytest.approx(result.summary["passivity"]["injected_energy_J_per_kg"])


def test_a_headless_wam_mic_process_loads_no_gl_backend_and_still_renders():
    """The console script's setup (sim.gl.no_backend_at_import) on a machine without a
    display: dm_control chooses no renderer, and the video's own EGL context renders (a red
    box, seen by a named camera, as the video's cameras are)."""
    scene = (
        "<mujoco><worldbody><light pos='0 0 2'/>"
        "<camera name='side' pos='0 -1 0' xyaxes='1 0 0 0 0 1'/>"
        "<geom type='box' size='.25 .25 .25' rgba='1 0 0 1'/></worldbody></mujoco>"
    )
    code = "\n".join(
        [
            "from wam_mic.sim import gl",
            "assert gl.no_backend_at_import()",
            "import mujoco",
            "import dm_control._render as render",
            "from wam_mic.review.video import _Offscreen",
            "assert render.BACKEND == 'off', render.BACKEND",
            f"model = mujoco.MjModel.from_xml_string({scene!r})",
            "data = mujoco.MjData(model)",
            "mujoco.mj_forward(model, data)",
            "with _Offscreen(model, 'side', 64, 48, shadows=False) as camera:",
            "    frame = camera(data).astype(int)",
            "red = (frame[..., 0] > 100) & (frame[..., 1] < 60) & (frame[..., 2] < 60)",
            "assert frame.shape == (48, 64, 3) and 300 < red.sum() < 64 * 48, red.sum()",
        ]
    )
    env = {k: v for k, v in os.environ.items() if k not in ("MUJOCO_GL", "DISPLAY")}
    env.pop("WAYLAND_DISPLAY", None)
    env.pop("PYOPENGL_PLATFORM", None)
    done = subprocess.run(
        [sys.executable, "-c", code], env=env, capture_output=True, text=True, check=False
    )
    assert done.returncode == 0, done.stderr


def test_the_torques_lines_are_named_as_the_arms_joints(wam, tmp_path):
    """``plots/joint_torque`` and ``plots/joint_torque_ratio`` name their lines with the
    run's arm's joints (its description's, in the order of ``tau``)."""
    result, path = wam
    renamed = dataclasses.replace(
        result.scene.robot, joints=tuple(f"wam_{name}" for name in result.scene.robot.joints)
    )
    other = dataclasses.replace(result, scene=dataclasses.replace(result.scene, robot=renamed))
    for run, written, joints in (
        (result, path, result.scene.robot.joints),
        (other, recording.write_recording(other, tmp_path / "renamed.rrd"), renamed.joints),
    ):
        store = _store(written)
        for entity in (entities.JOINT_TORQUE, entities.JOINT_TORQUE_RATIO):
            table = store.reader(index=entities.TIMELINE, contents=f"/{entity}").to_arrow_table()
            names = table.column(f"/{entity}:SeriesLines:names").to_pylist()
            assert {tuple(n) for n in names if n is not None} == {joints}, run.scenario.name
    assert len(joints) == result.log.tau.shape[1]
