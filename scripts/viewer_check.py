"""``make viewer-check``: open a demo episode in rerun's web viewer in headless Chromium and check every view.

1. Finds Chromium (``chromium``, ``chromium-browser``, ``google-chrome``); where it is missing and this runs
   as root with ``apt-get``, installs the Debian ``chromium`` package (``apt-get update`` once). Without a
   browser it prints ``viewer-check skipped: <why>`` and exits 0, so machines without one pass.
2. Builds a small demo ``.rrd`` (a 7 s synthetic moving-object session, ingested, labelled in the clone,
   logged with ``vibeact.viz.episode.visualize_episode`` and an estimator's predictions) under ``--out``.
3. Serves it with ``rerun --serve-web`` on 127.0.0.1 and opens the web viewer in headless Chromium
   (software WebGL: loading takes about a minute, several on a busy machine), driven over the DevTools
   protocol.
4. Screenshots the default layout (as the viewer opens the recording) and the episode's fastest slipping
   instant (time cursor set through the viewer's JavaScript handle), then checks that every visible view
   shows data there (:mod:`vibeact.viz.viewcheck`: ink pixels per view region).

Exit 0 when every view shows data (or skipped), 2 with one line naming the empty views otherwise.
``--images DIR`` also writes small copies of the screenshots (e.g. ``docs/images``).
"""

from __future__ import annotations

import argparse
import asyncio
import base64
import contextlib
import io
import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
import urllib.parse
import urllib.request
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
BROWSERS = ("chromium", "chromium-browser", "google-chrome", "google-chrome-stable")
CHROMIUM_FLAGS = ("--headless", "--no-sandbox", "--disable-gpu", "--use-gl=angle", "--use-angle=swiftshader",
                  "--enable-unsafe-swiftshader", "--disable-quic", "--no-first-run", "--disable-background-networking",
                  "--disable-component-update", "--disable-sync", "--hide-scrollbars", "--mute-audio")
WIDTH, HEIGHT = 1920, 1080


class CheckError(Exception):
    """A failure of the check itself (one line for the user)."""


# ── the browser ──────────────────────────────────────────────────────────────────────────────────────


def find_chromium() -> str | None:
    for name in BROWSERS:
        path = shutil.which(name)
        if path:
            return path
    return None


def ensure_chromium(install: bool) -> tuple[str | None, str]:
    """A Chromium executable, installed with apt-get where missing and allowed; else None and why."""
    path = find_chromium()
    if path:
        return path, f"found {path}"
    if not install:
        return None, "no Chromium on PATH and --no-install given"
    if shutil.which("apt-get") is None:
        return None, "no Chromium on PATH and no apt-get to install it"
    if os.geteuid() != 0:
        return None, "no Chromium on PATH and not root, so apt-get cannot install it (apt-get install chromium)"
    env = {**os.environ, "DEBIAN_FRONTEND": "noninteractive"}
    for cmd in (["apt-get", "update"], ["apt-get", "install", "-y", "chromium"]):
        print("$ " + " ".join(cmd), flush=True)
        r = subprocess.run(cmd, env=env, capture_output=True, text=True)
        if r.returncode != 0:
            tail = (r.stderr or r.stdout).strip().splitlines()[-1:] or [""]
            return None, f"`{' '.join(cmd)}` failed ({r.returncode}): {tail[0]}"
    path = find_chromium()
    return (path, f"installed {path}") if path else (None, "apt-get installed chromium but it is not on PATH")


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def wait_http(url: str, timeout_s: float) -> None:
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        with contextlib.suppress(OSError):
            urllib.request.urlopen(url, timeout=2).read(64)
            return
        time.sleep(0.5)
    raise CheckError(f"{url} did not answer within {timeout_s:.0f} s")


class Page:
    """One Chromium tab over the DevTools protocol (``websockets``)."""

    def __init__(self, ws) -> None:
        self.ws, self.n = ws, 0

    async def call(self, method: str, **params):
        self.n += 1
        mid = self.n
        await self.ws.send(json.dumps({"id": mid, "method": method, "params": params}))
        while True:
            msg = json.loads(await self.ws.recv())
            if msg.get("id") == mid:
                if "error" in msg:
                    raise CheckError(f"DevTools {method}: {msg['error'].get('message')}")
                return msg.get("result", {})

    async def screenshot(self) -> bytes:
        return base64.b64decode((await self.call("Page.captureScreenshot", format="png"))["data"])

    async def js(self, expression: str):
        r = await self.call("Runtime.evaluate", expression=expression, returnByValue=True, awaitPromise=True)
        if "exceptionDetails" in r:
            d = r["exceptionDetails"]
            raise CheckError(f"JavaScript {expression!r}: {d.get('exception', {}).get('description') or d.get('text')}")
        return r.get("result", {}).get("value")


@contextlib.contextmanager
def processes(*cmds: list[str], logs: Path):
    """Start ``cmds`` (niced, output to ``logs``), stop them at the end."""
    procs = []
    try:
        for i, cmd in enumerate(cmds):
            log = open(logs / f"process_{i}.log", "w")  # noqa: SIM115 (closed with the process)
            # a session of its own: `rerun` and Chromium start child processes, stopped with their group
            procs.append((subprocess.Popen(["nice", "-n", "10", *cmd], stdout=log, stderr=subprocess.STDOUT,
                                           start_new_session=True), log))
        yield [p for p, _ in procs]
    finally:
        for p, log in reversed(procs):
            with contextlib.suppress(ProcessLookupError):
                os.killpg(p.pid, signal.SIGTERM)
            try:
                p.wait(timeout=10)
            except subprocess.TimeoutExpired:
                with contextlib.suppress(ProcessLookupError):
                    os.killpg(p.pid, signal.SIGKILL)
            log.close()


def png_array(png: bytes) -> np.ndarray:
    from PIL import Image

    return np.asarray(Image.open(io.BytesIO(png)).convert("RGB"))


async def settle(page: Page, timeout_s: float, every_s: float = 10.0, least_s: float = 0.0) -> bytes:
    """Screenshots every ``every_s`` until two in a row are the same (the viewer has loaded and drawn)."""
    t0, prev = time.monotonic(), None
    while time.monotonic() - t0 < timeout_s:
        await asyncio.sleep(every_s)
        png = await page.screenshot()
        img = png_array(png)
        if prev is not None and time.monotonic() - t0 >= least_s and np.array_equal(img, prev):
            return png
        prev = img
    raise CheckError(f"the viewer did not settle within {timeout_s:.0f} s")


# ── the demo recording ───────────────────────────────────────────────────────────────────────────────


def build_demo(out: Path, checkpoint: str | None) -> tuple[Path, float, float, str]:
    """The demo ``.rrd``, the times [s] of its fastest slip and of its end, and the estimator used (the
    labelled dataset is reused when present)."""
    import shutil as sh

    from vibeact import schema
    from vibeact.clone.label import label_dataset
    from vibeact.data.dataset import open_dataset
    from vibeact.data.ingest import ingest
    from vibeact.estimator.model import TactileEstimator
    from vibeact.synth.session import synthesize
    from vibeact.viz.episode import visualize_episode

    repo = "local/viewer_check"
    labelled = out / "labelled"
    if not (labelled / "meta" / "info.json").is_file():
        work = Path(tempfile.mkdtemp(prefix="build_", dir=out))
        synthesize("moving-object", 0.12, 3, work / "raw", session_seconds=7.2, progress=False)
        ingest([work / "raw"], repo, work / "dataset", progress=False)
        label_dataset(open_dataset(repo, work / "dataset"), work / "labelled", progress=False)
        sh.rmtree(labelled, ignore_errors=True)
        (work / "labelled").rename(labelled)
        sh.rmtree(work, ignore_errors=True)
    ds = open_dataset(repo, labelled)
    speed = ds.episode_columns(0)[schema.LABEL_SLIP_SPEED_KEY].max(1)
    ts = np.asarray(ds.columns([schema.TIMESTAMP_KEY], [0])[schema.TIMESTAMP_KEY]).reshape(-1)
    slip_t = float(ts[int(np.argmax(speed))] - ts[0])
    end_t = float(ts[-1] - ts[0])
    if checkpoint is None:
        demo = REPO / "outputs" / "demo" / "estimator" / "finetune" / "best"
        if (demo / "config.json").is_file():
            checkpoint = str(demo)
        else:
            checkpoint = str(out / "untrained_estimator")
            if not (Path(checkpoint) / "config.json").is_file():
                TactileEstimator().save_pretrained(checkpoint)
    rrd = out / "viewer_check.rrd"
    tmp = rrd.with_suffix(".tmp.rrd")
    visualize_episode(repo, labelled, 0, checkpoint=checkpoint, save=tmp, prediction_stride=10)
    tmp.replace(rrd)
    return rrd, slip_t, end_t, checkpoint


# ── the check ────────────────────────────────────────────────────────────────────────────────────────


def rerun_executable() -> str:
    here = Path(sys.executable).with_name("rerun")
    found = str(here) if here.is_file() else shutil.which("rerun")
    if not found:
        raise CheckError("no `rerun` executable next to this Python or on PATH (pip install rerun-sdk)")
    return found


async def drive(chromium: str, rrd: Path, slip_t: float, end_t: float, out: Path,
                timeout_s: float) -> dict[str, bytes]:
    import websockets

    grpc, web = free_port(), free_port()
    profile = Path(tempfile.mkdtemp(prefix="chromium_", dir=out))
    serve = [rerun_executable(), "--serve-web", "--bind", "127.0.0.1", "--port", str(grpc),
             "--web-viewer-port", str(web), str(rrd)]
    browser = [chromium, *CHROMIUM_FLAGS, f"--user-data-dir={profile}", "--remote-debugging-port=0",
               f"--window-size={WIDTH},{HEIGHT}", "about:blank"]
    shots: dict[str, bytes] = {}
    try:
        with processes(serve, browser, logs=out):
            wait_http(f"http://127.0.0.1:{web}/", 60)
            port_file = profile / "DevToolsActivePort"
            end = time.monotonic() + 60
            while not (port_file.is_file() and port_file.read_text().strip()):
                if time.monotonic() > end:
                    raise CheckError(f"{chromium} did not start its DevTools endpoint (see {out}/process_1.log)")
                time.sleep(0.3)
            devtools = int(port_file.read_text().split()[0])
            targets = json.load(urllib.request.urlopen(f"http://127.0.0.1:{devtools}/json", timeout=10))
            ws_url = next(t["webSocketDebuggerUrl"] for t in targets if t.get("type") == "page")
            async with websockets.connect(ws_url, max_size=2**28, open_timeout=30, ping_interval=None) as ws:
                page = Page(ws)
                await page.call("Emulation.setDeviceMetricsOverride", width=WIDTH, height=HEIGHT,
                                deviceScaleFactor=1, mobile=False)
                source = urllib.parse.quote(f"rerun+http://127.0.0.1:{grpc}/proxy", safe="")
                # the light theme: the pixel tests assume its pale backgrounds
                await page.call("Page.navigate", url=f"http://127.0.0.1:{web}/?url={source}&theme=light")
                t0 = time.monotonic()
                handle, rec = await loaded(page, end_t, timeout_s)
                print(f"viewer loaded the recording up to {end_t:.2f} s after {time.monotonic() - t0:.0f} s",
                      flush=True)
                shots["default"] = await settle(page, timeout_s)
                print(f"viewer settled after {time.monotonic() - t0:.0f} s", flush=True)
                await page.js(f"{handle}.set_playing({json.dumps(rec)}, false)")
                # a duration timeline's time is in nanoseconds here
                await page.js(f"{handle}.set_time_for_timeline({json.dumps(rec)}, 'timestamp', {slip_t * 1e9})")
                now = await page.js(f"{handle}.get_time_for_timeline({json.dumps(rec)}, 'timestamp')")
                print(f"time cursor set to {slip_t:.3f} s (the viewer reports {float(now) / 1e9:.3f} s)", flush=True)
                shots["slip"] = await settle(page, timeout_s, every_s=8.0)
    finally:
        shutil.rmtree(profile, ignore_errors=True)
    return shots


async def viewer_handle(page: Page) -> str:
    """A JavaScript name for the viewer's ``WebHandle`` (its control API).

    The page keeps the handle in a local variable only (its ``window._handle`` receives the result of
    ``start()``, undefined), but polls ``handle.has_panicked()`` every second: wrapping that method on the
    prototype catches the instance at its next call.
    """
    name = "window.__vibeact_viewer"
    await page.js("(() => { const p = wasm_bindgen.WebHandle.prototype; if (p.__vibeact) return; "
                  "const f = p.has_panicked; p.has_panicked = function () { window.__vibeact_viewer = this; "
                  "return f.apply(this, arguments); }; p.__vibeact = true; })()")
    for _ in range(40):
        await asyncio.sleep(0.5)
        if await page.js(f"typeof {name} === 'object' && {name} !== null"):
            return name
    raise CheckError("could not reach the viewer's WebHandle (has_panicked() was not called within 20 s)")


async def loaded(page: Page, end_t: float, timeout_s: float) -> tuple[str, str]:
    """Wait until the viewer shows a recording on the ``timestamp`` timeline whose time cursor (following
    the newest data, as the viewer opens a recording) has reached ``end_t``: all data has arrived."""
    t0, handle, last = time.monotonic(), None, None
    while time.monotonic() - t0 < timeout_s:
        await asyncio.sleep(5.0)
        if handle is None:
            if not await page.js("typeof wasm_bindgen !== 'undefined' && !!wasm_bindgen.WebHandle"):
                continue
            handle = await viewer_handle(page)
        rec = await page.js(f"{handle}.get_active_recording_id() || ''")
        if not rec:
            continue
        timeline = await page.js(f"{handle}.get_active_timeline({json.dumps(rec)}) || ''")
        last = await page.js(f"{handle}.get_time_for_timeline({json.dumps(rec)}, 'timestamp')")
        if timeline == "timestamp" and last is not None and float(last) / 1e9 >= end_t - 0.05:
            return handle, rec
    at = "no time" if last is None else f"{float(last) / 1e9:.2f} s"
    raise CheckError(f"the viewer did not load the recording within {timeout_s:.0f} s (time cursor at {at})")


def small_png(png: bytes, width: int = 1280) -> bytes:
    """A smaller copy for the docs (palette PNG)."""
    from PIL import Image

    img = Image.open(io.BytesIO(png)).convert("RGB")
    img = img.resize((width, round(img.height * width / img.width)), Image.LANCZOS)
    buf = io.BytesIO()
    img.quantize(colors=256, method=Image.Quantize.MEDIANCUT).save(buf, format="PNG", optimize=True)
    return buf.getvalue()


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0], formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--out", type=Path, default=REPO / "outputs" / "viewer_check", help="screenshots, logs, the .rrd")
    p.add_argument("--images", type=Path, default=None, help="also write small screenshots here (docs/images)")
    p.add_argument("--prefix", default="viewer", help="file name prefix of the screenshots")
    p.add_argument("--rrd", type=Path, default=None, help="check this .rrd (logged by vibeact.viz) instead")
    p.add_argument("--slip-time", type=float, default=0.0, help="with --rrd: the instant of the second shot [s]")
    p.add_argument("--end-time", type=float, default=0.0, help="with --rrd: its last timestamp [s]")
    p.add_argument("--checkpoint", default=None, help="estimator for the demo (default: the demo's, or untrained)")
    p.add_argument("--timeout", type=float, default=900.0, help="seconds the viewer may take to load, and to settle")
    p.add_argument("--no-install", action="store_true", help="do not apt-get install Chromium where missing")
    args = p.parse_args(argv)
    try:
        chromium, why = ensure_chromium(install=not args.no_install)
        if chromium is None:
            print(f"viewer-check skipped: {why}")
            return 0
        print(f"viewer-check: {why}", flush=True)
        args.out.mkdir(parents=True, exist_ok=True)
        if args.rrd is not None:
            rrd, slip_t, end_t, estimator = args.rrd, args.slip_time, args.end_time, "(given .rrd)"
        else:
            rrd, slip_t, end_t, estimator = build_demo(args.out, args.checkpoint)
        print(f"viewer-check: {rrd} ({rrd.stat().st_size / 1e6:.1f} MB, estimator {estimator}), "
              f"fastest slip at {slip_t:.2f} s", flush=True)
        shots = asyncio.run(drive(chromium, rrd, slip_t, end_t, args.out, args.timeout))
        return report(shots, args)
    except CheckError as e:
        print(f"viewer-check failed: {e}")
        return 2


def report(shots: dict[str, bytes], args) -> int:
    from vibeact.viz.episode import blueprint
    from vibeact.viz.viewcheck import judge, place

    views = place(blueprint(predictions=True, labels=True, scene=True), WIDTH, HEIGHT)
    empty: list[str] = []
    for name, png in shots.items():
        path = args.out / f"{args.prefix}_{name}.png"
        path.write_bytes(png)
        if args.images is not None:
            args.images.mkdir(parents=True, exist_ok=True)
            (args.images / f"{args.prefix}_{name}.png").write_bytes(small_png(png))
        verdicts = judge(png_array(png), views)
        print(f"\n{name}: {path}")
        for v in verdicts:
            flag = "ok   " if v.shows_data else "EMPTY"
            print(f"  {flag} {v.view.kind:12s} {v.ink:6.3f} (>= {v.threshold:.3f})  {v.view.name}")
        empty += [f"{name}: {v.view.name}" for v in verdicts if not v.shows_data]
    if empty:
        print(f"viewer-check failed: {len(empty)} views show no data: " + "; ".join(empty))
        return 2
    print(f"\nviewer-check passed: {len(views)} views show data in both screenshots")
    return 0


if __name__ == "__main__":
    sys.exit(main())
