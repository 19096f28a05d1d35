"""Look at a rerun recording in a real browser, headless: rerun's web viewer in Chromium.

Serves ``RECORDING.rrd`` with ``rerun --serve-web`` (the viewer's own web server and gRPC
proxy, rerun 0.41), opens it in headless Chromium through Playwright, waits for the viewer to
load, and saves a screenshot. This is how the screenshots in docs/closedloop.md and
docs/flowplan.md were made, on a machine with no display.

Needs what the project does not install: ``pip install playwright`` and a Chromium (Debian:
``apt-get install chromium``, found at /usr/bin/chromium; ``--chromium PATH`` otherwise).
Nothing is downloaded at run time.

    python examples/rerun_screenshot.py ep.rrd ep.png [--wait 30] [--size 1600x1000]
"""

from __future__ import annotations

import argparse
import os
import shutil
import signal
import socket
import subprocess
import sys
import time
import urllib.parse
from pathlib import Path

# Chromium flags for a closed network: without the background-networking ones it keeps trying
# (and failing) to reach Google's hosts; the SwiftShader ones give WebGL without a GPU.
CHROMIUM_ARGS = ["--no-sandbox", "--disable-background-networking", "--disable-component-update",
                 "--disable-sync", "--no-first-run", "--disable-quic",
                 "--enable-unsafe-swiftshader", "--use-angle=swiftshader",
                 "--ignore-gpu-blocklist"]


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def wait_for_port(port: int, timeout_s: float) -> None:
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        with socket.socket() as s:
            if s.connect_ex(("127.0.0.1", port)) == 0:
                return
        time.sleep(0.2)
    raise TimeoutError(f"nothing listens on port {port} after {timeout_s:g} s")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("recording", type=Path)
    ap.add_argument("out", type=Path, help="the screenshot (PNG)")
    ap.add_argument("--wait", type=float, default=30.0,
                    help="seconds to let the viewer load the wasm and the data (default 30)")
    ap.add_argument("--size", default="1600x1000", help="window WIDTHxHEIGHT (default 1600x1000)")
    ap.add_argument("--chromium", default="/usr/bin/chromium", help="the Chromium executable")
    args = ap.parse_args(argv)
    if not args.recording.is_file():
        ap.error(f"no recording at {args.recording}")
    rerun = shutil.which("rerun")
    if rerun is None:
        ap.error("the `rerun` command is not on PATH (pip install rerun-sdk)")
    if not Path(args.chromium).is_file():
        ap.error(f"no Chromium at {args.chromium} (apt-get install chromium, or --chromium)")
    try:
        from playwright.sync_api import sync_playwright
    except ImportError:
        ap.error("playwright is not installed (pip install playwright)")
    try:
        width, height = (int(v) for v in args.size.lower().split("x"))
    except ValueError:
        ap.error(f"--size must be WIDTHxHEIGHT, got {args.size!r}")

    web, grpc = free_port(), free_port()
    server = subprocess.Popen([rerun, "--serve-web", "--web-viewer-port", str(web), "--port",
                               str(grpc), str(args.recording.resolve())],
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                              env={"PATH": "", "RERUN_ANALYTICS": "0"},
                              start_new_session=True)
    try:
        wait_for_port(web, 30.0)
        proxy = urllib.parse.quote(f"rerun+http://localhost:{grpc}/proxy", safe="")
        url = f"http://127.0.0.1:{web}/?url={proxy}"
        with sync_playwright() as p:
            browser = p.chromium.launch(executable_path=args.chromium, headless=True,
                                        args=CHROMIUM_ARGS)
            page = browser.new_page(viewport={"width": width, "height": height})
            page.goto(url)
            time.sleep(args.wait)
            page.screenshot(path=str(args.out))
            version = browser.version
            browser.close()
    finally:
        # the `rerun` entry point runs the viewer binary as a child: end the whole group
        # (terminating the wrapper alone left the server serving, and busy, after we exit)
        os.killpg(server.pid, signal.SIGTERM)
        server.wait(timeout=10)
    print(f"wrote {args.out} ({url} in Chromium {version})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
