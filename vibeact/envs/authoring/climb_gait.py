"""A scripted finger gait for the climbs: how far a hand-written policy gets (``docs/tasks.md``).

``python -m vibeact.envs.authoring.climb_gait <task> [--seeds 10] [--steps 400] [--baselines] [--figure PATH]``
runs :class:`FingerGait` on seeds 0..n-1 with all of Table S.3 and prints, per seed, the best climb Δz, success,
the step of a drop and the return; ``--baselines`` adds the returns of holding still and of a uniform random
policy on the same seeds; ``--figure`` writes a plot of Δz over the episode.

The gait works in Cartesian fingertip space, so it does not care how the wrist draw turned the hand: a *carry*
stroke moves every touching fingertip up (world +z) by ``stroke`` while it keeps pressing toward the object's axis,
then a *return* moves one finger at a time (ring, middle, index, thumb): off the object by ``lift``, down by
``stroke``, back in until it touches. A finger returns only while the thumb (or, for the thumb, two fingers) and
one more fingertip hold the object. Joint deltas come from each finger's tip Jacobian (damped least squares).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import mujoco
import numpy as np

from vibeact import schema
from vibeact.envs.base import HAND_DELTA
from vibeact.envs.climb import ENVS, ClimbEnv
from vibeact.envs.ik import FINGER_JOINTS

_ARM = schema.NUM_ARM_JOINTS
_UP = np.array([0.0, 0.0, 1.0])
#: Order of the fingers' return strokes (schema.FINGERS indices: ring, middle, index, thumb).
RETURN_ORDER = (2, 1, 0, 3)


class FingerGait:
    """Carry / return finger gait (module docstring); ``act()`` gives the next 23-D action."""

    def __init__(self, env: ClimbEnv, stroke: float = 0.03, speed: float = 0.0015, press: float = 0.0004,
                 reach: float = 0.0015, lift: float = 0.012, hold_force: float = 2.0, touch_force: float = 0.2,
                 return_speed: float = 0.002):
        self.env = env
        self.stroke, self.speed, self.press, self.reach, self.lift = stroke, speed, press, reach, lift
        self.return_speed = return_speed
        self.hold_force, self.touch_force = hold_force, touch_force
        self._jac = np.zeros((3, env.model.nv))
        self.phase, self.sub, self.k, self.cur = "carry", "out", 0, 0

    def _inward(self, f: int) -> np.ndarray:
        """Unit vector from fingertip ``f`` toward the object's axis, perpendicular to it."""
        pose = self.env.object_pose()
        mat = np.zeros(9)
        mujoco.mju_quat2Mat(mat, pose[3:])
        axis = mat.reshape(3, 3)[:, 2]
        r = self.env.tip_positions()[f] - pose[:3]
        r -= (r @ axis) * axis
        return -r / max(float(np.linalg.norm(r)), 1e-9)

    def _joint_step(self, f: int, d: np.ndarray) -> np.ndarray:
        e = self.env
        mujoco.mj_jacSite(e.model, e.data, self._jac, None, e.scene.fingertip_sites[schema.FINGERS[f]])
        j = self._jac[:, e.scene.hand_dof_adr[FINGER_JOINTS[schema.FINGERS[f]]]]
        return j.T @ np.linalg.solve(j @ j.T + 1e-4 * np.eye(3), d)

    def _squeeze(self, f: int, force: float, touching: bool) -> np.ndarray:
        """Reach in when off the object, press a little while under ``hold_force``, else nothing."""
        step = self.reach if not touching else (self.press if force < self.hold_force else 0.0)
        return step * self._inward(f)

    def act(self) -> np.ndarray:
        forces = self.env.object_forces()
        on = forces > self.touch_force
        d = np.zeros((schema.NUM_FINGERS, 3))
        if self.phase == "carry":
            held = on[3] and on[:3].sum() >= 2
            for f in range(schema.NUM_FINGERS):
                d[f] = (self.speed * _UP if held else 0.0) + self._squeeze(f, forces[f], on[f])
            self.k += int(held)
            if self.k * self.speed >= self.stroke:
                self.phase, self.sub, self.k, self.cur = "return", "out", 0, 0
        else:
            f = RETURN_ORDER[self.cur]
            others = np.delete(np.arange(schema.NUM_FINGERS), f)
            for g in others:
                d[g] = self._squeeze(g, forces[g], on[g])
            anchored = (on[:3].sum() >= 2) if f == 3 else (on[3] and on[others[others < 3]].any())
            if self.sub == "out":
                if anchored:
                    d[f] = -self.return_speed * self._inward(f)
                    self.k += 1
                if self.k * self.return_speed >= self.lift:
                    self.sub, self.k = "down", 0
            elif self.sub == "down":
                d[f] = -1.5 * self.return_speed * _UP
                self.k += 1
                if self.k * 1.5 * self.return_speed >= self.stroke:
                    self.sub, self.k = "in", 0
            else:
                d[f] = self.return_speed * self._inward(f)
                self.k += 1
                if forces[f] > 0.5 or self.k > 20:
                    self.cur, self.sub, self.k = self.cur + 1, "out", 0
                    if self.cur >= len(RETURN_ORDER):
                        self.phase = "carry"
        a = np.zeros(self.env.action_dim)
        for f in range(schema.NUM_FINGERS):
            sl = FINGER_JOINTS[schema.FINGERS[f]]
            a[_ARM + sl.start: _ARM + sl.stop] = self._joint_step(f, d[f]) / HAND_DELTA
        return np.clip(a, -1.0, 1.0)


def episode(env: ClimbEnv, seed: int, act) -> dict:
    """One episode from ``reset(seed)`` with ``act()`` giving each action: the Δz trace [m], best Δz, success, the
    step of the first drop, the return."""
    env.reset(seed=seed)
    z0, total, drop, trace = env.object_z(), 0.0, None, []
    for t in range(env.episode_steps):
        _, r, _, _, info = env.step(act())
        total += r
        trace.append(env.object_z() - z0)
        if info["dropped"] and drop is None:
            drop = t
    return {"seed": seed, "wrist_yaw_deg": float(np.rad2deg(env.wrist[0])), "best_dz": max(trace),
            "success": bool(info["success"]), "drop_step": drop, "return": total, "dz": trace}


def trial(task: str, seeds: int = 10, steps: int = 400, baselines: bool = False, **gait) -> list[dict]:
    """One episode of :class:`FingerGait` (``gait``: its settings) per seed (:func:`episode`); with ``baselines``
    each row also has ``hold`` and ``random``: the episodes of a zero action and of a uniform random one."""
    env = ENVS[task](tactile="none", episode_steps=steps)
    out = []
    for seed in range(seeds):
        row = episode(env, seed, FingerGait(env, **gait).act)
        if baselines:
            rng = np.random.default_rng(seed)
            row["hold"] = episode(env, seed, lambda: np.zeros(env.action_dim))
            row["random"] = episode(env, seed, lambda rng=rng: rng.uniform(-1.0, 1.0, env.action_dim))
        out.append(row)
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m vibeact.envs.authoring.climb_gait",
                                 description=__doc__.splitlines()[0])
    ap.add_argument("task", choices=sorted(ENVS))
    ap.add_argument("--seeds", type=int, default=10)
    ap.add_argument("--steps", type=int, default=400)
    ap.add_argument("--figure", type=Path, default=None, help="PNG of Δz over the episode, one line per seed")
    ap.add_argument("--baselines", action="store_true",
                    help="also run holding still and a uniform random policy on each seed and compare the returns")
    args = ap.parse_args(argv)
    if args.seeds < 1 or args.steps < 1:
        ap.error("--seeds and --steps must be at least 1")
    rows = trial(args.task, args.seeds, args.steps, baselines=args.baselines)
    print(f"{args.task}: FingerGait, {args.steps} actions, Table S.3 on; success needs Δz >= "
          f"{ENVS[args.task].default_config().success_dz:.2f} m with >= 2 tips")
    extra = f" {'hold':>8} {'random':>8}" if args.baselines else ""
    print(f"{'seed':>4} {'wrist°':>7} {'best dz [mm]':>12} {'success':>8} {'drop at':>8} {'return':>8}{extra}")
    for r in rows:
        extra = f" {r['hold']['return']:8.1f} {r['random']['return']:8.1f}" if args.baselines else ""
        print(f"{r['seed']:>4} {r['wrist_yaw_deg']:7.0f} {r['best_dz'] * 1e3:12.1f} {str(r['success']):>8} "
              f"{str(r['drop_step']):>8} {r['return']:8.1f}{extra}")
    best = np.array([r["best_dz"] for r in rows])
    drops = sum(r["drop_step"] is not None for r in rows)
    print(f"best dz: median {np.median(best) * 1e3:.1f} mm, max {best.max() * 1e3:.1f} mm; "
          f"{sum(r['success'] for r in rows)}/{len(rows)} successes, {drops} drops")
    if args.baselines:
        mean = {k: np.mean([r[k]["return"] if k != "gait" else r["return"] for r in rows])
                for k in ("gait", "hold", "random")}
        wins = sum(r["return"] > max(r["hold"]["return"], r["random"]["return"]) for r in rows)
        print(f"mean return: gait {mean['gait']:.1f}, holding still {mean['hold']:.1f} "
              f"({sum(r['hold']['drop_step'] is not None for r in rows)} drops), uniform random "
              f"{mean['random']:.1f} ({sum(r['random']['drop_step'] is not None for r in rows)} drops); "
              f"the gait out-earns both on {wins}/{len(rows)} seeds")
    if args.figure is not None:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, ax = plt.subplots(figsize=(6, 3.2))
        for r in rows:
            ax.plot(np.asarray(r["dz"]) * 100, lw=1)
        ax.axhline(ENVS[args.task].default_config().success_dz * 100, color="k", ls="--", lw=1, label="success Δz")
        ax.set_ylim(-5, 13)
        ax.set_xlabel("action")
        ax.set_ylabel("object Δz [cm]")
        ax.set_title(f"{args.task}: scripted finger gait, {len(rows)} seeds")
        ax.legend(loc="lower left")
        fig.tight_layout()
        args.figure.parent.mkdir(parents=True, exist_ok=True)
        fig.savefig(args.figure, dpi=90)
        print(f"wrote {args.figure}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
