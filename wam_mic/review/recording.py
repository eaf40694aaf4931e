"""The Rerun recording of a run: scene, robot motion, impedance and errors on the ``sim_time`` axis.

Entity paths (task-frame quantities live under ``world/task``, whose transform is the task
frame's origin in the world, so they are logged in task coordinates [m]):

==========================================  ====================================================
``world``                                   world frame, z up (MuJoCo's)
``world/bodies/<body>``                     WAM runs: a body's pose (Transform3D); static for
                                            the pedestal and table, per logged tick for the
                                            links, the bag, the hand and the human
``world/bodies/<body>/<geom>``              the body's visible geoms (groups 0-2) as boxes,
                                            capsules, cylinders, spheres, meshes, in its frame
``world/task``                              the arm's task frame (the WAM's shoulder), with
                                            its axes
``world/task/ee/actual``                    EE position (point), per logged tick
``world/task/ee/desired``                   the policy's ``x_des`` (point), per logged tick
``world/task/hand``                         the human's intended hand, the policy's input
``world/task/hand_grip``                    the human's physical hand, its grip (point)
``world/task/hand_grip/force``              the force the human applies to the bag's handle
                                            (arrow, 2 cm per N), when the human holds it
``world/task/paths/{actual,desired,hand}``  the whole run's paths (static line strips)
``world/task/demonstrations/demo<i>/{ee,hand}``  demonstrated paths (static line strips)
``world/task/probes``                       the uncertainty probe points p1, p2, ... (static)
``world/task/ee/stiffness``                 stiffness ellipsoid at the EE (see below)
``world/task/ee/perturbation``              the external force (arrow) while it acts
``plots/energy``                            ``diag(E)`` [m^2/s^2], series x1, x2, x3
``plots/stiffness``, ``plots/damping``      ``diag(K_P)`` [N/m], ``diag(K_V)`` [N s/m]
``plots/variance/{position,velocity}``      GP variance of ``x_des`` [m^2], ``xd_des`` [m^2/s^2]
``plots/tracking_error/{position,velocity}``  ``x - x_des`` [m], ``xd - xd_des`` [m/s]
``plots/perturbation_force``                ``f_ext`` [N], when the scenario perturbs
``plots/joint_torque``                      arm runs: ``tau`` [N m], joint1..jointN
``plots/joint_torque_ratio``                WAM runs: ``tau / tau_max`` [-]: +-1 is the limit
``plots/passivity``                         energy the varying stiffness injected so far, and
                                            the energy tank's level when on [J/kg]
``plots/human_force``                       WAM runs, the human holding the bag: the force on
                                            its handle [N], x1, x2, x3
``plots/hand_deviation``                    WAM runs: the hand's grip minus its intent [m]
``video/side``                              with a video: the MuJoCo "side" camera's frames
``run/summary``                             ``summary.json`` (static text)
==========================================  ====================================================

**Stiffness ellipsoid.** The symmetric part of ``K_P`` is diagonalised,
``K_P = V diag(k) V^T``; the ellipsoid's axes are the eigenvectors ``V`` and its half-axes
``STIFFNESS_SCALE * k`` (1 mm per N/m): long where the robot resists a displacement, flat
where it yields. (The compliance ellipsoid, half-axes ``1/k``, would be metres long far from
the data, where ``k`` is 0.1 N/m.)

**Logged ticks.** Every ``1/rate`` seconds (nearest tick), plus the first and last tick, the
tick of each per-axis maximum of ``diag(K_P)`` and ``diag(K_V)`` (so the recording's peaks
are exactly ``summary.json``'s ``gains``), and each perturbation's first and last active tick
and the first tick after it (so the arrow appears and disappears when the force does).

**Blocks.** Everything logged per tick is sent in blocks of at most :data:`BLOCK_TICKS`
logged ticks, one ``send_columns`` per entity and block: the recording's working memory is
one block's columns, whatever the run's length. The data are those of one call per entity
(the same rows, times and values); only the file's chunking differs.
"""

from __future__ import annotations

import math
import numbers
import os
import threading
import uuid
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, BinaryIO

import numpy as np
import rerun as rr
from scipy.spatial.transform import Rotation

from wam_mic.errors import InputError, StorageError
from wam_mic.experiments.metrics import AXES
from wam_mic.experiments.runner import RunResult, summary_json
from wam_mic.review.blueprints import blueprint
from wam_mic.review.entities import (
    AXIS_COLORS,
    BODIES,
    COLOR_ACTUAL,
    COLOR_DEMO,
    COLOR_DESIRED,
    COLOR_FORCE,
    COLOR_HAND,
    COLOR_HUMAN_FORCE,
    COLOR_STIFFNESS,
    DAMPING,
    DEFAULT_RATE,
    DEMONSTRATIONS,
    EE_ACTUAL,
    EE_DESIRED,
    ENERGY,
    ERROR_POSITION,
    ERROR_VELOCITY,
    FORCE_SCALE,
    HAND,
    HAND_DEVIATION,
    HAND_GRIP,
    HUMAN_FORCE,
    HUMAN_FORCE_ARROW,
    HUMAN_FORCE_SCALE,
    JOINT_COLORS,
    JOINT_TORQUE,
    JOINT_TORQUE_RATIO,
    PASSIVITY,
    PATHS,
    PERTURBATION,
    PERTURBATION_FORCE,
    PROBES,
    STIFFNESS,
    STIFFNESS_ELLIPSOID,
    STIFFNESS_SCALE,
    SUMMARY,
    TASK,
    TIMELINE,
    VARIANCE_POSITION,
    VARIANCE_VELOCITY,
    VIDEO,
    WORLD,
    human_holds,
    nearest_ticks,
    replay,
)
from wam_mic.storage import atomic_path, storage_error

if TYPE_CHECKING:
    import rerun.blueprint as rrb

    from wam_mic.review.video import Video
    from wam_mic.sim.log import TickLog
    from wam_mic.sim.scene import Scene


def logged_ticks(log: TickLog, rate: float = DEFAULT_RATE) -> np.ndarray:
    """Indices of the ticks the recording logs, sorted, unique (see the module docstring).

    Args:
        log: the run's :class:`~wam_mic.sim.log.TickLog`.
        rate: samples per simulated second [Hz].

    Raises:
        InputError: ``rate`` is not a positive finite number.
    """
    valid = isinstance(rate, numbers.Real) and not isinstance(rate, bool)
    if not valid or not math.isfinite(rate) or rate <= 0.0:
        raise InputError(f"rate: expected a positive number of samples per second, got {rate!r}")
    n = len(log.time)
    nearest = nearest_ticks(log.time, rate)
    k_P = np.diagonal(log.command.K_P, axis1=1, axis2=2)
    k_V = np.diagonal(log.command.K_V, axis1=1, axis2=2)
    active = np.any(log.f_ext != 0.0, axis=1)
    edges = np.flatnonzero(np.diff(active.astype(np.int8)))
    extra = [
        [0, n - 1],
        np.argmax(k_P, axis=0),
        np.argmax(k_V, axis=0),
        edges,
        edges + 1,  # on: the first active tick; off: the first tick after the pulse
        np.flatnonzero(active[:1]),
    ]
    return np.unique(np.concatenate([nearest, *[np.asarray(e, dtype=int) for e in extra]]))


Checkpoint = Callable[[], None]
"""Called between blocks of logging; raises to stop it."""

BLOCK_TICKS = 4096
"""Most logged ticks sent in one ``send_columns`` call [ticks].

What one call sends is built in memory first: for a WAM run, ~30 moving bodies x 7 floats
per tick, so a block bounds that memory where a whole long run would not. 4096 rows is
also the size up to which Rerun's store merges small chunks
(``RERUN_CHUNK_MAX_ROWS``'s default): a block is a chunk of the size a viewer aims for.
"""


def _blocks(
    log: TickLog, ticks: np.ndarray, checkpoint: Checkpoint | None = None
) -> Iterator[tuple[np.ndarray, list[rr.TimeColumn]]]:
    """The logged ``ticks`` in blocks of at most :data:`BLOCK_TICKS`, in order;
    ``checkpoint()`` is called before each block (it may raise to stop the logging).

    Yields:
        ``(block, index)``: the block's tick indices, shape (B,), and its ``sim_time``
        column [s] from the run's first tick, the ``indexes`` of a ``send_columns`` call.
    """
    for start in range(0, len(ticks), BLOCK_TICKS):
        if checkpoint is not None:
            checkpoint()
        block = ticks[start : start + BLOCK_TICKS]
        yield block, [rr.TimeColumn(TIMELINE, duration=log.time[block] - log.time[0])]


def run_scene(result: RunResult) -> Scene | None:
    """The run's MuJoCo :class:`~wam_mic.sim.scene.Scene` (the one it ran in), or ``None``
    for a unit-mass run (no robot)."""
    return result.scene


def log_run(
    result: RunResult,
    recording: rr.RecordingStream,
    *,
    rate: float = DEFAULT_RATE,
    scene: Scene | None = None,
    checkpoint: Checkpoint | None = None,
) -> np.ndarray:
    """Log ``result`` into ``recording``; return the logged tick indices.

    Args:
        result: the run (a :class:`~wam_mic.experiments.runner.RunResult`).
        recording: where to log (a file, a viewer, memory).
        rate: samples per simulated second [Hz] of everything that changes.
        scene: the run's :class:`~wam_mic.sim.scene.Scene` if already built (WAM runs);
            rebuilt from the scenario otherwise.
        checkpoint: called before each block of logged ticks; what it raises stops the
            logging (:func:`write_recording`'s check that the file is still being written).
    """
    log = result.log
    ticks = logged_ticks(log, rate)
    if scene is None:
        scene = run_scene(result)
    origin = np.zeros(3) if scene is None else np.asarray(scene.task_frame_origin)

    recording.send_recording_name(f"{result.scenario.name} (seed {result.seed})")
    recording.log(WORLD, rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
    recording.log(TASK, rr.Transform3D(translation=origin), rr.TransformAxes3D(0.15), static=True)
    if scene is not None:
        _log_bodies(recording, scene, log, ticks, checkpoint)
    _log_task_space(recording, result, ticks, checkpoint)
    joints = () if scene is None else scene.robot.joints
    _log_series(recording, log, ticks, checkpoint, joints=joints)
    if result.injected_power is not None:
        _log_passivity(recording, result, ticks, checkpoint)
    recording.log(
        SUMMARY,
        rr.TextDocument(
            "```json\n" + summary_json(result.summary) + "```",
            media_type=rr.MediaType.MARKDOWN,
        ),
        static=True,
    )
    return ticks


def _log_bodies(recording, scene, log, ticks, checkpoint=None) -> None:
    """Static geoms per body, static poses of fixed bodies, per-tick poses of moving ones."""
    import mujoco

    from wam_mic.review import geometry

    model = scene.model
    data = mujoco.MjData(model)
    scene.reset(data)
    geoms = geometry.visible_geoms(model)
    drawn = sorted({g.body_id for g in geoms})
    for g in geoms:
        path = f"{BODIES}/{geometry.body_entity(model, g.body_id)}/{g.path}"
        recording.log(path, g.pose, g.shape, static=True)

    moving = geometry.moving_bodies(model)
    for b in drawn:
        if not moving[b]:
            recording.log(
                f"{BODIES}/{geometry.body_entity(model, b)}", body_pose(data, b), static=True
            )
    moving_drawn = [b for b in drawn if moving[b]]
    paths = [f"{BODIES}/{geometry.body_entity(model, b)}" for b in moving_drawn]

    for block, index in _blocks(log, ticks, checkpoint):
        translation = np.empty((len(moving_drawn), len(block), 3))
        quaternion = np.empty((len(moving_drawn), len(block), 4))
        for k, n in enumerate(block):
            replay(scene, data, log, n)
            mujoco.mj_kinematics(model, data)
            translation[:, k] = data.xpos[moving_drawn]
            quaternion[:, k] = data.xquat[moving_drawn][:, [1, 2, 3, 0]]  # MuJoCo wxyz -> xyzw
        for i, path in enumerate(paths):
            recording.send_columns(
                path,
                indexes=index,
                columns=rr.Transform3D.columns(
                    translation=translation[i], quaternion=quaternion[i]
                ),
            )


CHUNK_BYTES = 1 << 20
"""Largest batch of JPEG frames sent to Rerun at once [bytes] (a chunk holds one batch)."""


def log_video(
    recording: rr.RecordingStream,
    video: Video,
    entity: str = VIDEO,
    *,
    checkpoint: Checkpoint | None = None,
) -> None:
    """Log a :class:`~wam_mic.review.video.Video`'s frames as images at their times on
    ``sim_time``; ``checkpoint()`` is called before each chunk (as in :func:`log_run`).

    Sent in chunks of at most :data:`CHUNK_BYTES` rather than one chunk of every frame: a
    viewer fed over the network then gets the images in
    pieces, and Rerun's store keeps chunks near its usual size.
    """
    start = 0
    while start < len(video.frames_jpeg):
        if checkpoint is not None:
            checkpoint()
        stop, size = start, 0
        while stop < len(video.frames_jpeg) and (
            stop == start or size + len(video.frames_jpeg[stop]) <= CHUNK_BYTES
        ):
            size += len(video.frames_jpeg[stop])
            stop += 1
        frames = list(video.frames_jpeg[start:stop])
        recording.send_columns(
            entity,
            indexes=[rr.TimeColumn(TIMELINE, duration=video.times[start:stop])],
            columns=rr.EncodedImage.columns(blob=frames, media_type=["image/jpeg"] * len(frames)),
        )
        start = stop


def body_pose(data, body: int) -> rr.Transform3D:
    """The pose of MuJoCo body ``body`` in ``data`` as a Rerun transform (world frame)."""
    w, x, y, z = data.xquat[body]
    return rr.Transform3D(translation=data.xpos[body], quaternion=rr.Quaternion(xyzw=[x, y, z, w]))


def stiffness_ellipsoids(K_P: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Half-axes and orientations of the stiffness ellipsoids of a batch of ``K_P``.

    Args:
        K_P: stiffness matrices, shape (M, 3, 3) [N/m].

    Returns:
        ``half_sizes`` (M, 3) [m], ``STIFFNESS_SCALE`` times the eigenvalues of the symmetric
        part of ``K_P``, and ``quaternions`` (M, 4), (x, y, z, w), rotating the ellipsoid's
        axes onto the eigenvectors.
    """
    K_P = np.asarray(K_P, dtype=float)
    stiffness, axes = np.linalg.eigh(0.5 * (K_P + np.swapaxes(K_P, 1, 2)))
    # eigh may return a left-handed basis; flipping one eigenvector keeps it an eigenvector.
    axes[..., 2] *= np.sign(np.linalg.det(axes))[:, None]
    return STIFFNESS_SCALE * np.clip(stiffness, 0.0, None), Rotation.from_matrix(axes).as_quat()


def _log_task_space(recording, result, ticks, checkpoint=None) -> None:
    log = result.log
    command = log.command
    # Each moving point: its entity, positions, colour, radius, label, and its path's name.
    points: tuple = (
        (EE_ACTUAL, log.x, COLOR_ACTUAL, 0.015, "EE", "actual"),
        (EE_DESIRED, command.x_des, COLOR_DESIRED, 0.012, "x_des", "desired"),
        (HAND, log.hand, COLOR_HAND, 0.015, "hand", "hand"),
    )
    if log.hand_grip is not None:
        points += ((HAND_GRIP, log.hand_grip, COLOR_HUMAN_FORCE, 0.01, "grip", "hand_grip"),)
    for path, _, color, radius, label, _ in points:
        recording.log(
            path,
            rr.Points3D.from_fields(colors=[color], radii=[radius], labels=[label]),
            static=True,
        )
    for _, positions, color, _, _, name in points:
        recording.log(
            f"{PATHS}/{name}",
            rr.LineStrips3D([positions[ticks]], colors=[color], radii=[0.002]),
            static=True,
        )
    for i, demo in enumerate(result.demonstrations):
        for name, positions, color in (("ee", demo.x, COLOR_DEMO), ("hand", demo.hand, COLOR_HAND)):
            recording.log(
                f"{DEMONSTRATIONS}/demo{i}/{name}",
                rr.LineStrips3D([positions], colors=[(*color, 110)], radii=[0.0015]),
                static=True,
            )
    probes = np.asarray(result.probe_points)
    if len(probes):
        recording.log(
            PROBES,
            rr.Points3D(
                probes,
                labels=[f"p{i + 1}" for i in range(len(probes))],
                colors=[(120, 120, 120)],
                radii=[0.01],
            ),
            static=True,
        )
    recording.log(
        STIFFNESS_ELLIPSOID,
        rr.Ellipsoids3D.from_fields(
            colors=[COLOR_STIFFNESS], fill_mode=rr.components.FillMode.MajorWireframe
        ),
        static=True,
    )
    perturbed = bool(np.any(log.f_ext[ticks] != 0.0))
    if perturbed:
        recording.log(
            PERTURBATION, rr.Arrows3D.from_fields(colors=[COLOR_FORCE], radii=[0.006]), static=True
        )
    holds = human_holds(log)
    if holds:
        recording.log(
            HUMAN_FORCE_ARROW,
            rr.Arrows3D.from_fields(colors=[COLOR_HUMAN_FORCE], radii=[0.004]),
            static=True,
        )

    for block, index in _blocks(log, ticks, checkpoint):
        for path, positions, *_ in points:
            recording.send_columns(
                path, indexes=index, columns=rr.Points3D.columns(positions=positions[block])
            )
        half_sizes, quaternions = stiffness_ellipsoids(command.K_P[block])
        recording.send_columns(
            STIFFNESS_ELLIPSOID,
            indexes=index,
            columns=rr.Ellipsoids3D.columns(
                centers=log.x[block], half_sizes=half_sizes, quaternions=quaternions
            ),
        )
        if holds:
            recording.send_columns(
                HUMAN_FORCE_ARROW,
                indexes=index,
                columns=rr.Arrows3D.columns(
                    origins=log.hand_grip[block], vectors=HUMAN_FORCE_SCALE * log.human_force[block]
                ),
            )
        if perturbed:
            force = log.f_ext[block]
            active = np.any(force != 0.0, axis=1)
            # One arrow on the ticks the force acts, an empty batch (no arrow) on the others.
            recording.send_columns(
                PERTURBATION,
                indexes=index,
                columns=rr.Arrows3D.columns(
                    origins=log.x[block][active], vectors=FORCE_SCALE * force[active]
                ).partition(active.astype(np.int64)),
            )


def _log_series(recording, log, ticks, checkpoint=None, *, joints: Sequence[str] = ()) -> None:
    """The ``plots/`` series; ``joints``: the arm's joint names, which name its torques'
    lines (none for a unit-mass run, which has no torques)."""
    perturbed = bool(np.any(log.f_ext != 0.0))
    for k, (block, index) in enumerate(_blocks(log, ticks, checkpoint)):
        for path, values, names, colors in _series(log, block, perturbed=perturbed, joints=joints):
            if k == 0:
                recording.log(
                    path, rr.SeriesLines(names=list(names), colors=list(colors)), static=True
                )
            recording.send_columns(path, indexes=index, columns=rr.Scalars.columns(scalars=values))


def _series(
    log, block, *, perturbed: bool, joints: Sequence[str] = ()
) -> Iterator[tuple[str, np.ndarray, Sequence[str], Sequence[tuple]]]:
    """The ``plots/`` series at the ticks ``block``, shape (B,): ``(path, values (B, S),
    names (S,), colors (S,))`` each; ``perturbed`` adds the perturbation force; ``joints``
    names the torques' lines, one per column of ``log.tau``."""
    command = log.command[block]
    for path, values in (
        (ENERGY, command.energy),
        (STIFFNESS, np.diagonal(command.K_P, axis1=1, axis2=2)),
        (DAMPING, np.diagonal(command.K_V, axis1=1, axis2=2)),
        (VARIANCE_POSITION, command.variance[:, :3]),
        (VARIANCE_VELOCITY, command.variance[:, 3:]),
        (ERROR_POSITION, log.x[block] - command.x_des),
        (ERROR_VELOCITY, log.xd[block] - command.xd_des),
    ):
        yield path, values, AXES, AXIS_COLORS
    if perturbed:
        yield PERTURBATION_FORCE, log.f_ext[block], AXES, AXIS_COLORS
    if human_holds(log):
        yield HUMAN_FORCE, log.human_force[block], AXES, AXIS_COLORS
    if log.hand_grip is not None:
        yield HAND_DEVIATION, log.hand_grip[block] - log.hand[block], AXES, AXIS_COLORS
    if log.tau is not None:
        names = list(joints)
        if len(names) != log.tau.shape[1]:
            raise ValueError(f"joints: {len(names)} names for {log.tau.shape[1]} torques")
        tau = log.tau[block]
        yield JOINT_TORQUE, tau, names, JOINT_COLORS
        yield JOINT_TORQUE_RATIO, tau / log.tau_max, names, JOINT_COLORS


def _log_passivity(recording, result: RunResult, ticks, checkpoint=None) -> None:
    """The energy the varying stiffness injected so far (the running integral of the
    positive part of its power: sampled, it keeps every spike's energy) and the tank's
    level when there is a tank, [J/kg]."""
    assert result.injected_power is not None and result.tank_level is not None
    log, power, tank_level = result.log, result.injected_power, result.tank_level
    dt = float(log.time[1] - log.time[0]) if len(log) > 1 else 0.0
    tank = not np.all(np.isnan(tank_level))
    names = ["injected energy", "tank"] if tank else ["injected energy"]
    colors = [(214, 39, 40), (31, 119, 180)][: len(names)]
    recording.log(PASSIVITY, rr.SeriesLines(names=names, colors=colors), static=True)
    # The positive power summed through tick `last`, carried from block to block: summing on
    # from it gives each tick the whole run's cumulative sum, bit for bit.
    summed, last = 0.0, -1
    for block, index in _blocks(log, ticks, checkpoint):
        # running[i]: the positive power summed through tick last + i.
        running = np.cumsum(np.r_[summed, np.clip(power[last + 1 : block[-1] + 1], 0.0, None)])
        columns = [running[block - last] * dt]
        if tank:
            columns.append(tank_level[block])
        recording.send_columns(
            PASSIVITY, indexes=index, columns=rr.Scalars.columns(scalars=np.stack(columns, axis=1))
        )
        summed, last = running[-1], block[-1]


def new_recording() -> rr.RecordingStream:
    """A fresh recording stream of application ``wam_mic`` with a new id, no sink yet.

    A new id per run: the viewer merges the data of streams that share an id.

    Raises:
        InputError: the environment variable ``RERUN`` turns Rerun off (it would silently
            drop everything logged).
    """
    recording = rr.RecordingStream(
        "wam_mic", recording_id=uuid.uuid4(), send_properties=True, default_enabled=True
    )
    if not rr.is_enabled(recording):
        raise InputError(
            f"RERUN={os.environ.get('RERUN', '')}: Rerun is turned off in this environment; "
            "unset RERUN to record (or skip the recording)"
        )
    return recording


def write_recording(
    result: RunResult,
    path: str | os.PathLike,
    *,
    rate: float = DEFAULT_RATE,
    video: Video | None = None,
) -> Path:
    """Write the run's recording to ``path`` (an ``.rrd`` file; folders created); return it.

    The file is written whole or not at all (:func:`wam_mic.storage.atomic_path`): a reader
    never sees half a recording, and a failed write leaves ``path`` as it was. Rerun encodes
    the recording as it is logged and this process writes the bytes (:class:`_PipedFile`),
    so that a full disk is an error here, raised as soon as a write fails, rather than in
    Rerun's own writer thread, where it would leave a flush waiting forever. No viewer is
    started and nothing goes over the network.

    Args:
        result: the run (a :class:`~wam_mic.experiments.runner.RunResult`).
        path: the ``.rrd`` file to write.
        rate: samples per simulated second [Hz] (see :func:`logged_ticks`).
        video: a :class:`~wam_mic.review.video.Video` of the run to log under ``video/side``.

    Raises:
        InputError: ``rate`` is not a positive finite number, or ``RERUN=off``.
        StorageError: writing the file failed (disk full, a file-size limit, permission);
            the message names ``path``.
    """
    path = Path(path)
    logged_ticks(result.log, rate)  # check the rate before creating anything
    recording = new_recording()
    scene = run_scene(result)
    layout = blueprint(result, video=video is not None, scene=scene)
    with (
        atomic_path(path) as tmp,
        open(tmp, "wb") as file,
        _PipedFile(recording, file, path, layout) as sink,
    ):
        log_run(result, recording, rate=rate, scene=scene, checkpoint=sink.check)
        if video is not None:
            log_video(recording, video, checkpoint=sink.check)
        sink.flush()
    return path


COPY_BYTES = 1 << 20
"""Most bytes of the encoded recording read from Rerun and written at once [bytes]."""

FLUSH_POLL = 0.25
"""Longest wait in one call to Rerun's flush [s]: between calls, signals are answered and
the copy is checked."""


class _PipedFile:
    """``recording``'s sink: Rerun's file sink writing into a pipe, which a thread of this
    process copies into ``file``; a context manager.

    Rerun's own file writer, on a failed write, ends its thread and leaves every later flush
    waiting forever (signals unanswered). Here Rerun only ever writes into the pipe, which
    never fails: the copy thread reads it to its end whatever happens, writing what it reads
    into ``file`` until a write fails, then discarding. The failure is kept and raised, as a
    :class:`~wam_mic.errors.StorageError` naming ``path``, by :meth:`check` (between blocks
    of logging), :meth:`flush` and on leaving the block. The bytes are Rerun's encoding,
    unchanged: the file is the ``.rrd`` that ``recording.save(path)`` writes, footer
    included. Memory added to Rerun's own queue: the pipe's buffer and one read of at most
    :data:`COPY_BYTES`; the file is written as the recording is logged.

    Rerun opens the pipe through its name, ``/dev/fd/N`` (Linux, macOS).

    On leaving the block the recording is disconnected (which writes the footer) and the
    copy thread joined; leaving with an exception discards what is still being written.
    """

    def __init__(
        self, recording: rr.RecordingStream, file: BinaryIO, path: Path, layout: rrb.Blueprint
    ) -> None:
        self._recording = recording
        self._file = file
        self._path = path
        self._layout = layout
        self._error: BaseException | None = None
        self._discard = False
        self._read_fd = self._write_fd = -1
        self._thread: threading.Thread | None = None

    def __enter__(self) -> _PipedFile:
        self._read_fd, self._write_fd = os.pipe()
        self._thread = threading.Thread(target=self._copy, name="wam_mic-rrd-copy", daemon=True)
        self._thread.start()
        try:
            # Rerun opens the pipe anew through its name. This process's own write end stays
            # open until Rerun is done, so that the copy never sees the pipe's end early.
            self._recording.save(f"/dev/fd/{self._write_fd}", default_blueprint=self._layout)
        except BaseException:
            self._close()
            raise
        return self

    def _copy(self) -> None:
        while True:
            try:
                data = os.read(self._read_fd, COPY_BYTES)
            except OSError as exc:  # reading a pipe does not fail; if it did, stop
                self._error = self._error or exc
                break
            if not data:
                break
            if self._error is None and not self._discard:
                try:
                    self._file.write(data)
                except BaseException as exc:  # kept: check() raises it in the main thread
                    self._error = exc
        os.close(self._read_fd)

    def check(self) -> None:
        """Raise the copy's failure, if it failed.

        Raises:
            StorageError: a write to the file failed (the message names the file).
        """
        error = self._error
        if error is None:
            return
        if isinstance(error, OSError):
            raise storage_error(error, self._path) from None
        raise error

    def flush(self) -> None:
        """Wait until everything logged so far is in the file, in waits of at most
        :data:`FLUSH_POLL` (signals are answered between them).

        Raises:
            StorageError: a write failed, or the copy stopped.
        """
        assert self._thread is not None
        while True:
            self.check()
            if not self._thread.is_alive():
                raise StorageError(0, f"the copy of Rerun's data stopped writing {self._path}")
            try:
                self._recording.flush(timeout_sec=FLUSH_POLL)
                return
            except RuntimeError as exc:
                if "timed out" not in str(exc):
                    raise StorageError(0, f"rerun failed ({exc}) writing {self._path}") from None

    def __exit__(self, exc_type, exc, tb) -> None:
        failed = exc_type is not None
        try:
            if not failed:
                self.flush()
        except BaseException:
            failed = True
            raise
        finally:
            self._discard = failed  # what Rerun still writes is read, and dropped
            self._close()
        if not failed:
            self.check()  # the footer, written by disconnect, went through the copy too

    def _close(self) -> None:
        """Disconnect Rerun (it writes the footer and closes the pipe), close this process's
        write end and wait for the copy to reach the pipe's end."""
        try:
            if self._thread is not None and self._thread.is_alive():
                self._recording.disconnect()
        finally:
            os.close(self._write_fd)
            if self._thread is not None:
                self._thread.join()
