"""Live rerun logging of a running deployment, one control step at a time, on the episode logger's entity paths.

A deployment loop calls :meth:`LiveLogger.log_step` once per control step::

    viz = LiveLogger(scene=env.scene, save="run.rrd")          # or spawn=True, or rec=<a RecordingStream>
    for step in loop:
        viz.log_step(t, state, tactile, action, audio_block=block, scene_data=env.data)
    viz.close()

``tactile`` is the 12-D vector the policy sees (``schema.TACTILE_NAMES``): the estimator's output goes to
``predictions/`` (the default ``tactile_root``), a simulator's contact-derived vector to ``labels/`` when
``tactile_root="labels"``. Joint velocities are differentiated from successive states. Audio blocks go to
``audio/<mic>`` (same decimation as episodes) and a spectrogram of the last second is logged every
``spectrogram_every`` steps. The 3D scene follows ``scene_data`` (the ``MjData`` of ``scene.model``), or, without
it, the joint state through forward kinematics of the scene.
"""

from __future__ import annotations

from pathlib import Path

import mujoco
import numpy as np

from vibeact import schema
from vibeact.viz import episode as ev
from vibeact.viz import layout


class LiveLogger:
    """Per-step rerun logging with the entity layout of :mod:`vibeact.viz.episode`.

    Parameters
    ----------
    rec
        A recording stream to log to; otherwise one is made (``application_id``) and saved to ``save`` (an
        ``.rrd`` path) or sent to a spawned viewer (``spawn``) — with neither, data stays in memory.
    scene
        The :class:`~vibeact.clone.scene.Scene` of the rig (an env's ``scene``): enables the 3D view, contacts
        and slip arrows.
    tactile_root
        ``"predictions"`` (estimated tactile) or ``"labels"`` (simulated tactile).
    """

    def __init__(
        self,
        rec=None,
        *,
        application_id: str = "vibeact/live",
        save: str | Path | None = None,
        spawn: bool = False,
        scene=None,
        tactile_root: str = ev.PREDICTIONS,
        sample_rate: int = schema.AUDIO_SAMPLE_RATE,
        audio_decimation: int = 12,
        spectrogram_every: int = 10,
        spectrogram_window_s: float = 1.0,
        db_range: tuple[float, float] | None = None,
        arrow_scale_s: float = layout.ARROW_SCALE_S,
        send_blueprint: bool = True,
    ) -> None:
        from vibeact.viz.rrd import new_recording

        if tactile_root not in (ev.PREDICTIONS, ev.LABELS):
            raise ValueError(f"tactile_root {tactile_root!r}: expected {ev.PREDICTIONS!r} or {ev.LABELS!r}")
        bp = self.live_blueprint(tactile_root, scene, spectrogram_window_s) if send_blueprint else None
        self._owns = rec is None
        if rec is None:
            rec = new_recording(application_id)
            if save is not None:
                Path(save).parent.mkdir(parents=True, exist_ok=True)
                rec.save(save, default_blueprint=bp)
            elif spawn:
                rec.spawn(default_blueprint=bp)
        elif bp is not None:
            rec.send_blueprint(bp)
        self.rec = rec
        self.save_path = Path(save) if save is not None else None
        self.scene = scene
        self.tactile_root = tactile_root
        self.sample_rate = sample_rate
        self.audio_decimation = audio_decimation
        self.spectrogram_every = max(1, spectrogram_every)
        self.spectrogram_window_s = spectrogram_window_s
        self.db_range = db_range
        self.arrow_scale_s = arrow_scale_s
        self.step = 0
        self._prev: tuple[float, np.ndarray] | None = None
        keep = int(round((spectrogram_window_s + 0.1) * sample_rate)) + 2048
        self._ring = np.zeros((schema.NUM_MICROPHONES, keep), dtype=np.float32)
        self._audio_seen = 0
        self._bodies: list[int] | None = None
        self._reader = None
        self._data = None
        self._styled = False
        self._scaled = False

    @staticmethod
    def live_blueprint(tactile_root: str, scene, audio_window_s: float):
        """The episode layout for what a live run logs: the tactile vector's quantities under
        ``tactile_root``, the camera on the hand of the scene's initial pose."""
        camera = None
        if scene is not None:
            data = mujoco.MjData(scene.model)
            mujoco.mj_forward(scene.model, data)
            camera = ev.episode_camera(scene.model, np.asarray(data.xpos)[None], [])
        return ev.blueprint(predictions=tactile_root == ev.PREDICTIONS, labels=tactile_root == ev.LABELS,
                            probabilities=False, scene=scene is not None, quantities=ev.PREDICTION_QUANTITIES,
                            camera=camera, audio_window_s=audio_window_s)

    # -- one step --

    def log_step(self, t: float, state, tactile, action, audio_block=None, scene_data=None) -> None:
        """Log control step ``self.step`` at time ``t`` [s since the run started].

        ``state``/``action`` (23,) in ``schema.JOINTS`` order, ``tactile`` (12,), ``audio_block`` (8, n) float32
        (the samples that arrived since the last step, the last one at ``t``), ``scene_data`` an ``MjData`` of
        ``scene.model`` after ``mj_forward``/``mj_step``.
        """
        import rerun as rr

        rec = self.rec
        if not self._styled:
            self._style()
        t = float(t)
        rec.set_time(ev.FRAME_TIMELINE, sequence=self.step)
        rec.set_time(ev.TIME_TIMELINE, duration=t)
        state = np.asarray(state, dtype=np.float64).reshape(-1)
        action = np.asarray(action, dtype=np.float64).reshape(-1)
        if self._prev is not None and t > self._prev[0]:
            velocity = (state - self._prev[1]) / (t - self._prev[0])
        else:
            velocity = np.zeros_like(state)
        self._prev = (t, state)
        for signal, values in (("state", state), ("velocity", velocity), ("action", action)):
            for part, cols in ev.JOINT_PARTS.items():
                rec.log(ev.joint_path(signal, part), rr.Scalars(values[cols]))

        z = np.asarray(tactile, dtype=np.float64).reshape(schema.TACTILE_DIM)
        parts = {"slip": z[0::3], "slip_magnitude": z[1::3], "onset": z[2::3]}
        for q, v in parts.items():
            for f, finger in enumerate(schema.FINGERS):
                rec.log(f"{self.tactile_root}/{q}/{finger}", rr.Scalars(v[f]))

        if audio_block is not None:
            self._audio(t, np.asarray(audio_block, dtype=np.float32))
        if self.scene is not None:
            self._scene(state, scene_data)
        self.step += 1

    def close(self) -> None:
        """Flush; finish the ``.rrd`` when this logger made the recording."""
        self.rec.flush()
        if self._owns:
            self.rec.disconnect()

    def __enter__(self) -> LiveLogger:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # -- parts --

    def _style(self) -> None:
        ev.log_fixed_styles(self.rec)
        ev.log_series_styles(self.rec, layout.series_styles(self.tactile_root, ev.PREDICTION_QUANTITIES))
        self._log_info()
        self._styled = True

    def _log_info(self) -> None:
        source = "the estimator (predictions/)" if self.tactile_root == ev.PREDICTIONS else "the simulator (labels/)"
        ev.log_info(self.rec, layout.info_markdown(
            title="live run", facts=[("tactile vector", f"from {source}"), ("time", "seconds since the run started")],
            sample_rate=self.sample_rate, audio_window_s=self.spectrogram_window_s,
            audio_decimation=self.audio_decimation, mel=ev.mel_parameters(self.sample_rate), db_range=self.db_range,
            arrow_scale_s=self.arrow_scale_s))

    def _audio(self, t: float, block: np.ndarray) -> None:
        if block.ndim != 2 or block.shape[0] != schema.NUM_MICROPHONES:
            raise ValueError(f"audio_block of shape {block.shape}: expected ({schema.NUM_MICROPHONES}, samples)")
        n = block.shape[1]
        if n:
            ev.send_audio(self.rec, block, t - n / self.sample_rate, sample_rate=self.sample_rate,
                          decimation=self.audio_decimation)
            keep = self._ring.shape[1]
            if n >= keep:
                self._ring[:] = block[:, -keep:]
            else:
                self._ring[:, :-n] = self._ring[:, n:]
                self._ring[:, -n:] = block
            self._audio_seen += n
        if self.step % self.spectrogram_every == 0 and self._audio_seen:
            import rerun as rr

            mel, hop_s = ev.log_mel(self._ring, self.sample_rate)
            if self.db_range is None:
                valid = mel[:, -max(1, int(self._audio_seen / (hop_s * self.sample_rate))):]
                self.db_range = ev.db_range_of(valid)
                self._log_info()  # now with the colour scale
            end_s = self._ring.shape[1] / self.sample_rate
            img = ev.spectrogram_images(mel, hop_s, np.array([end_s]), self.spectrogram_window_s, self.db_range)[0]
            fmt = rr.components.ImageFormat(width=img.shape[2], height=img.shape[1], color_model="L",
                                            channel_datatype="U8")
            if not self._scaled:
                mel_cfg = ev.mel_parameters(self.sample_rate)
                ev.log_spectrogram_scale(self.rec, img.shape[1], img.shape[2], mel_cfg["f_min"], mel_cfg["f_max"])
                self._scaled = True
            for ch, mic in enumerate(schema.MICROPHONES):
                self.rec.log(ev.spectrogram_path(mic), rr.DepthImage.from_fields(
                    buffer=img[ch].tobytes(), format=fmt, colormap=rr.components.Colormap.Inferno,
                    depth_range=(0.0, 255.0)))

    def _scene(self, state: np.ndarray, data) -> None:
        model = self.scene.model
        if self._bodies is None:
            tips = {int(g): layout.FINGER_COLORS[f] + (255,) for f in schema.FINGERS
                    for g in self.scene.fingertip_geoms[f]}
            self._bodies = ev.log_scene_geometry(self.rec, model, tips)
            self._reader = ev.ContactReader.of_scene(self.scene)
        if data is None:  # forward kinematics of the joint state; objects stay where the model has them
            if self._data is None:
                self._data = mujoco.MjData(model)
            data = self._data
            self.scene.set_frame(data, state, np.zeros_like(state))
            mujoco.mj_forward(model, data)
        ev.send_body_poses(self.rec, model, self._bodies, np.asarray(data.xpos)[None], np.asarray(data.xquat)[None],
                           None)
        ev.send_contacts(self.rec, [self._reader.read(data)], None, self.arrow_scale_s)
