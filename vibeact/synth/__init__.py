"""The synthetic rig: raw teleop recordings (``docs/recording_format.md``) with ground truth.

* :mod:`vibeact.synth.world` — a MuJoCo world of the rig with physics the clone does not know (friction,
  masses, poses, servo gains, latency, soft pads), stepped at 1 kHz, with the true per-finger contact state
  after every step and what the real rig's devices would log (joint states, mocap, calibration).
* :mod:`vibeact.synth.behaviours` — the scripted teleoperator: mink IK on palm and fingertip targets, and
  the episodes of both session kinds (touch / press / slide / release on the surface rig; grasp / lift /
  rotate / gait / slip / regrasp / release of free objects).
* :mod:`vibeact.synth.session` — one session end to end (world + operator + vibro-acoustic synthesizer +
  audio clock) written as a raw recording folder, and :func:`synthesize` for several.

``vibeact synth --kind fixed-object|moving-object --minutes M --seed S --out RAW_DIR`` is the command line.
"""

from vibeact.synth.session import run_session, synthesize, write_session

__all__ = ["run_session", "synthesize", "write_session"]
