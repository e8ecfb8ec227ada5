"""Mutation check: does the suite notice a small, deliberate bug?

Copies the working tree (tracked and untracked, not ignored files) to a scratch folder, then for each mutation
in :data:`MUTATIONS` replaces one exact piece of source text, runs the test selection that should catch it and
puts the file back. Prints a table: which mutation was caught, by which tests. A mutation whose text is no
longer found exactly once is reported as ``stale`` (the code moved on: update the list). ``make mutate`` runs it.

    python tests/mutation/run.py [--only NAME ...] [--no-baseline] [--markdown FILE] [--list] [--tests-from REV]

``--tests-from REV`` runs the suite of an older commit instead (its ``tests/``, whole files: the test files of
each selection that exist there), to see what that suite caught.

Nothing outside the scratch folder is changed. CPU heavy (a few minutes): run it with ``nice``.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import shutil
import subprocess
import sys
import tempfile
import time
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


@dataclass(frozen=True)
class Mutation:
    name: str
    file: str
    old: str
    new: str
    tests: tuple[str, ...]
    why: str


TACTILE = ("tests/test_tactile.py", "tests/test_tactile_reference.py")
REPLAY = ("tests/clone/test_replay.py::test_slip_speed_is_the_norm_over_both_tangents",
          "tests/clone/test_replay.py::test_motion_along_the_normal_is_not_slip",
          "tests/clone/test_replay.py::test_sliding_at_20_mm_s_is_slip",
          "tests/clone/test_replay.py::test_a_finger_moving_over_a_still_plate_slips_at_its_surface_speed")
LABEL = ("tests/clone/test_label.py::test_provenance_is_what_the_run_used_and_a_changed_resume_is_refused",)
SAFETY = ("tests/deploy/test_safety.py",)
EPISODES = ("tests/envs/test_episodes.py", "tests/envs/test_base.py::test_same_seed_same_rollout")
ROUTING = ("tests/estimator/test_routing.py::test_each_finger_hears_its_own_microphones_only",
           "tests/estimator/test_routing.py::test_per_finger_parts_move_their_finger_only[ie_ih]",
           "tests/estimator/test_routing.py::test_each_gate_belongs_to_its_microphone_s_finger[se_sh]")

MUTATIONS: tuple[Mutation, ...] = (
    # ── the dense tactile variants and the smoother ──
    Mutation("tactile.fast_ema", "vibeact/tactile.py", "ema_slip_fast: float = 0.4", "ema_slip_fast: float = 0.5",
             TACTILE, "wrong fast-EMA constant"),
    Mutation("tactile.slow_ema", "vibeact/tactile.py", "ema_slip_slow: float = 0.05", "ema_slip_slow: float = 0.1",
             TACTILE, "wrong slow-EMA constant"),
    Mutation("tactile.contact_ema", "vibeact/tactile.py", "ema_contact: float = 0.2", "ema_contact: float = 0.25",
             TACTILE, "wrong contact-EMA constant"),
    Mutation("tactile.ema_of_clipped_v", "vibeact/tactile.py", "out[3 * i] = self._fast[i].step(v)",
             "out[3 * i] = self._fast[i].step(min(v, p.m_max))", TACTILE, "fast EMA over clip(v), not v"),
    Mutation("tactile.skip_smoother", "vibeact/tactile.py", 'if self.variant == "dense+smoother":\n',
             "if False:\n", TACTILE, "dense+smoother silently skips the smoother"),
    Mutation("tactile.fill_last_valid", "vibeact/tactile.py", "x = _median(self.valid) if self.valid else 0.0",
             "x = self.valid[-1] if self.valid else 0.0", TACTILE, "fill with the last valid value, not the median"),
    Mutation("tactile.fill_window_3", "vibeact/tactile.py", "smoother_fill_s: float = 5 * schema.CONTROL_DT",
             "smoother_fill_s: float = 3 * schema.CONTROL_DT", TACTILE, "fill over the last 3 valid, not 5"),
    Mutation("tactile.median_window_3", "vibeact/tactile.py", "smoother_median_s: float = 5 * schema.CONTROL_DT",
             "smoother_median_s: float = 3 * schema.CONTROL_DT", TACTILE, "3-step sliding median, not 5"),
    Mutation("tactile.iir_alpha", "vibeact/tactile.py", "smoother_alpha: float = 0.15", "smoother_alpha: float = 0.2",
             TACTILE, "wrong IIR constant"),
    Mutation("tactile.cap_exclusive", "vibeact/tactile.py", "0.0 <= v <= self.cap", "0.0 <= v < self.cap",
             TACTILE, "a speed exactly at the cap counted invalid"),
    Mutation("tactile.b_without_contact", "vibeact/tactile.py",
             "out[3 * i] = 1.0 if c and v > p.slip_threshold else 0.0",
             "out[3 * i] = 1.0 if v > p.slip_threshold else 0.0", TACTILE, "legacy b ignores the contact flag"),
    Mutation("tactile.no_refractory", "vibeact/tactile.py", "if self.off_run >= self.refractory:",
             "if self.off_run >= 1:", TACTILE, "onset refractory of 1 off-step, not 2"),
    # ── replay ──
    Mutation("replay.one_tangent", "vibeact/clone/replay.py", "np.hypot(efc_vel[adr + 1], efc_vel[adr + 2])",
             "abs(efc_vel[adr + 1])", REPLAY, "slip speed from the first tangent row only"),
    Mutation("replay.with_normal", "vibeact/clone/replay.py", "np.hypot(efc_vel[adr + 1], efc_vel[adr + 2])",
             "np.sqrt(efc_vel[adr] ** 2 + efc_vel[adr + 1] ** 2 + efc_vel[adr + 2] ** 2)", REPLAY,
             "slip speed includes the normal velocity row"),
    Mutation("replay.recorded_velocity", "vibeact/clone/replay.py", 'if params.joint_velocity == "positions":',
             "if False:", REPLAY, "joint velocities as recorded, not from the positions (the default)"),
    # ── label provenance and resume ──
    Mutation("label.empty_replay", "vibeact/clone/label.py", '"replay": dataclasses.asdict(replay),',
             '"replay": {},', LABEL, "provenance: empty replay dict"),
    Mutation("label.constant_hash", "vibeact/clone/label.py", '"clone_model_sha256": scene.model_hash(),',
             '"clone_model_sha256": "0" * 64,', LABEL, "provenance: constant model hash"),
    Mutation("label.default_tactile", "vibeact/clone/label.py", '"tactile": dataclasses.asdict(params),',
             '"tactile": dataclasses.asdict(tactile.TactileParams()),', LABEL,
             "provenance: default tactile parameters recorded"),
    Mutation("label.no_resume_guard", "vibeact/clone/label.py", "if plan_file.exists() and json.loads(",
             "if False and json.loads(", LABEL, "resume with other settings not refused"),
    # ── safety ──
    Mutation("safety.no_upper_bound", "vibeact/deploy/safety.py", "np.all(palm <= self.box_hi)", "True",
             SAFETY, "palm: workspace box without its upper faces"),
    Mutation("safety.no_x_low", "vibeact/deploy/safety.py", "np.all(palm >= self.box_lo)",
             "np.all(palm[1:] >= self.box_lo[1:])", SAFETY, "palm: no lower x face"),
    Mutation("safety.tips_floor_only", "vibeact/deploy/safety.py",
             "np.any(tips < tip_lo, axis=1) | np.any(tips > self.box_hi, axis=1)",
             "np.zeros(len(tips), dtype=bool)", SAFETY, "fingertips: only the floor checked"),
    Mutation("safety.tips_no_y", "vibeact/deploy/safety.py", "tip_lo = np.r_[self.box_lo[:2], -np.inf]",
             "tip_lo = np.r_[self.box_lo[0], -np.inf, -np.inf]", SAFETY, "fingertips: no lower y face"),
    # ── env bookkeeping ──
    Mutation("env.no_stream_reset", "vibeact/envs/base.py", "        self._stream.reset()\n", "", EPISODES,
             "tactile history not reset between episodes"),
    Mutation("env.z_not_reset", "vibeact/envs/base.py",
             "        self.z = np.zeros(schema.TACTILE_DIM)\n        self._task", "        self._task", EPISODES,
             "reset returns the last episode's tactile vector"),
    Mutation("env.one_step_long", "vibeact/envs/base.py", "self.t >= self.episode_steps",
             "self.t > self.episode_steps", EPISODES, "episodes one step too long"),
    Mutation("env.snapshot_first_draw", "vibeact/envs/base.py",
             "self._compile(mass_scale=1.0)\n            mujoco.mj_resetData",
             "self._compile(mass_scale=mass_scale)\n            mujoco.mj_resetData", EPISODES,
             "pre-grasp snapshot taken under the first episode's mass draw"),
    # ── estimator routing ──
    Mutation("estimator.encoder_other_mics", "vibeact/estimator/model.py", "x[:, per * i:per * (i + 1)]",
             "x[:, per * ((i + 1) % 4):per * ((i + 1) % 4 + 1)]", ROUTING,
             "ie_ih: finger i's encoder on finger i+1's microphones"),
    Mutation("estimator.gates_reversed", "vibeact/estimator/model.py", "return emb * self.gates()[:, None]",
             "return emb * self.gates().flip(0)[:, None]", ROUTING, "microphone gates in reverse order"),
    Mutation("estimator.heads_other_amplitude", "vibeact/estimator/model.py", "head(emb[:, i], amp[:, i])",
             "head(emb[:, i], amp[:, (i + 1) % 4])", ROUTING,
             "independent heads read another finger's amplitude scalars"),
)


def copy_tree(dst: Path) -> None:
    """The tracked and untracked-not-ignored files of the working tree."""
    files = subprocess.run(["git", "ls-files", "-co", "--exclude-standard", "-z"], cwd=ROOT, check=True,
                           capture_output=True).stdout.decode().split("\0")
    for rel in filter(None, files):
        src = ROOT / rel
        if src.is_file():
            (dst / rel).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(src, dst / rel)


def old_suite(tree: Path, rev: str, mutations: list[Mutation]) -> list[Mutation]:
    """Put ``rev``'s tests/ into ``tree``; each mutation's selection becomes the whole files that exist there."""
    archive = subprocess.run(["git", "archive", rev, "tests"], cwd=ROOT, check=True, capture_output=True).stdout
    subprocess.run(["tar", "-x", "-C", str(tree)], input=archive, check=True)
    known = set(subprocess.run(["git", "ls-tree", "-r", "--name-only", rev, "tests"], cwd=ROOT, check=True,
                               capture_output=True, text=True).stdout.split())
    out = []
    for m in mutations:
        files = tuple(dict.fromkeys(t.split("::")[0] for t in m.tests if t.split("::")[0] in known))
        out.append(dataclasses.replace(m, tests=files))
    return out


def run_tests(tree: Path, tests: tuple[str, ...], timeout: float) -> tuple[int, list[str], float]:
    """pytest on ``tests`` in ``tree``: (exit code, failed/errored test names, seconds)."""
    report = tree / ".mutation-report.xml"
    report.unlink(missing_ok=True)
    env = {**os.environ, "PYTHONPATH": str(tree), "HF_HUB_OFFLINE": "1", "PYTHONDONTWRITEBYTECODE": "1"}
    t0 = time.perf_counter()
    try:
        rc = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", f"--junitxml={report}",
                             *tests], cwd=tree, env=env, capture_output=True, timeout=timeout).returncode
    except subprocess.TimeoutExpired:
        return -1, ["(timeout)"], time.perf_counter() - t0
    failed = []
    if report.exists():
        for case in ET.parse(report).iter("testcase"):
            if case.find("failure") is not None or case.find("error") is not None:
                failed.append(f"{case.get('classname', '').rsplit('.', 1)[-1]}::{case.get('name')}")
    return rc, failed, time.perf_counter() - t0


def short(names: list[str], n: int = 3) -> str:
    """The first ``n`` test functions (parametrisations merged) and how many more there are."""
    names = list(dict.fromkeys(name.split("[")[0] for name in names))
    out = ", ".join(names[:n])
    return out + (f" (+{len(names) - n})" if len(names) > n else "")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--only", nargs="*", default=None, help="run only these mutations (names or name prefixes)")
    ap.add_argument("--no-baseline", action="store_true", help="skip the unmutated run of every selection")
    ap.add_argument("--markdown", type=Path, help="also write the table (markdown) to this file")
    ap.add_argument("--list", action="store_true", help="list the mutations and exit")
    ap.add_argument("--tests-from", metavar="REV", help="run the test files of this commit's suite instead")
    ap.add_argument("--timeout", type=float, default=600.0, help="seconds per pytest run")
    args = ap.parse_args(argv)
    chosen = [m for m in MUTATIONS if not args.only or any(m.name.startswith(o) for o in args.only)]
    if args.list:
        for m in chosen:
            print(f"{m.name:32} {m.file:30} {m.why}")
        return 0
    if not chosen:
        print(f"no mutation matches {args.only}", file=sys.stderr)
        return 2
    rows = []
    with tempfile.TemporaryDirectory(prefix="vibeact-mutate-") as tmp:
        tree = Path(tmp)
        copy_tree(tree)
        if args.tests_from:
            chosen = old_suite(tree, args.tests_from, chosen)
        if not args.no_baseline:
            selections = sorted({t for m in chosen for t in m.tests})
            rc, failed, secs = run_tests(tree, tuple(selections), args.timeout)
            print(f"baseline: {len(selections)} selections, exit {rc}, {secs:.0f} s", flush=True)
            if rc != 0:
                print(f"the unmutated tree fails {short(failed, 10)}: fix that first", file=sys.stderr)
                return 2
        for m in chosen:
            if not m.tests:
                rows.append((m, "no test file", [], 0.0))
                continue
            path = tree / m.file
            text = path.read_text()
            n = text.count(m.old)
            if n != 1:
                rows.append((m, f"stale ({n} matches)", [], 0.0))
                print(f"{m.name}: stale, its text occurs {n} times in {m.file}", flush=True)
                continue
            path.write_text(text.replace(m.old, m.new))
            try:
                rc, failed, secs = run_tests(tree, m.tests, args.timeout)
            finally:
                path.write_text(text)
            status = "caught" if rc != 0 else "MISSED"
            rows.append((m, status, failed, secs))
            print(f"{m.name}: {status} in {secs:.0f} s {short(failed)}", flush=True)
    head = "| mutation | what it breaks | result | caught by |\n|---|---|---|---|"
    body = [f"| `{m.name}` | {m.why} | {status} | {short(failed, 4) or '-'} |" for m, status, failed, _ in rows]
    table = "\n".join([head, *body])
    caught = sum(1 for _, status, _, _ in rows if status == "caught")
    summary = f"{caught} of {len(rows)} mutations caught"
    print()
    print(table)
    print(summary)
    if args.markdown:
        args.markdown.write_text(table + "\n\n" + summary + "\n")
    return 0 if caught == len(rows) else 1


if __name__ == "__main__":
    sys.exit(main())
