"""Screenshot a recording in rerun's web viewer, in headless Chromium (SwiftShader WebGL).

    python scripts/viewer_screenshot.py RECORDING.rrd OUT.png [--wait 35] [--size 1600x1000]
        [--colors 256]

Starts ``rerun --web-viewer`` on free ports for the recording, opens it in headless Chromium
with a DevTools port, waits for the viewer to load the file (the page's load event comes
long before the wasm viewer has drawn anything, so ``chromium --screenshot`` alone catches
the splash screen), takes the screenshot over the DevTools protocol and stops both. Needs
only the standard library: the few WebSocket frames the protocol needs are written here.
"""

from __future__ import annotations

import argparse
import base64
import json
import os
import shutil
import signal
import socket
import struct
import subprocess
import sys
import tempfile
import time
import urllib.parse
import urllib.request
from pathlib import Path


def stop(proc: subprocess.Popen) -> None:
    """End ``proc`` and its children: `rerun` is a Python wrapper around the real binary,
    and chromium is a family of processes; terminating the first alone orphans the rest."""
    try:
        os.killpg(proc.pid, signal.SIGTERM)
        proc.wait(timeout=10)
    except ProcessLookupError:
        return
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def wait_port(port: int, timeout_s: float) -> None:
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        with socket.socket() as s:
            if s.connect_ex(("127.0.0.1", port)) == 0:
                return
        time.sleep(0.2)
    raise TimeoutError(f"nothing listens on port {port} after {timeout_s} s")


class DevTools:
    """A minimal client of one page's DevTools WebSocket (text frames, client-masked)."""

    def __init__(self, ws_url: str) -> None:
        u = urllib.parse.urlparse(ws_url)
        # a loaded machine renders a screenshot of a busy page slowly
        self.sock = socket.create_connection((u.hostname, u.port), timeout=300)
        key = base64.b64encode(os.urandom(16)).decode()
        self.sock.sendall(
            (
                f"GET {u.path} HTTP/1.1\r\nHost: {u.hostname}:{u.port}\r\nUpgrade: websocket\r\n"
                f"Connection: Upgrade\r\nSec-WebSocket-Key: {key}\r\n"
                "Sec-WebSocket-Version: 13\r\n\r\n"
            ).encode()
        )
        head = b""
        while b"\r\n\r\n" not in head:
            head += self.sock.recv(1)
        if b" 101 " not in head.split(b"\r\n")[0]:
            raise ConnectionError(head.decode(errors="replace"))
        self.next_id = 0

    def _send(self, text: str) -> None:
        data = text.encode()
        mask = os.urandom(4)
        n = len(data)
        hdr = bytes([0x81])
        if n < 126:
            hdr += bytes([0x80 | n])
        elif n < 1 << 16:
            hdr += bytes([0x80 | 126]) + struct.pack(">H", n)
        else:
            hdr += bytes([0x80 | 127]) + struct.pack(">Q", n)
        self.sock.sendall(hdr + mask + bytes(b ^ mask[i % 4] for i, b in enumerate(data)))

    def _recv_exact(self, n: int) -> bytes:
        buf = b""
        while len(buf) < n:
            chunk = self.sock.recv(n - len(buf))
            if not chunk:
                raise ConnectionError("DevTools closed the connection")
            buf += chunk
        return buf

    def _recv(self) -> str:
        parts = b""
        while True:
            b0, b1 = self._recv_exact(2)
            n = b1 & 0x7F
            if n == 126:
                n = struct.unpack(">H", self._recv_exact(2))[0]
            elif n == 127:
                n = struct.unpack(">Q", self._recv_exact(8))[0]
            parts += self._recv_exact(n)
            if b0 & 0x80:  # FIN
                return parts.decode()

    def call(self, method: str, **params) -> dict:
        self.next_id += 1
        self._send(json.dumps({"id": self.next_id, "method": method, "params": params}))
        while True:
            msg = json.loads(self._recv())
            if msg.get("id") == self.next_id:
                if "error" in msg:
                    raise RuntimeError(f"{method}: {msg['error']}")
                return msg.get("result", {})


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("recording", type=Path)
    ap.add_argument("out", type=Path)
    ap.add_argument("--wait", type=float, default=35.0, help="seconds to let the viewer load")
    ap.add_argument("--size", default="1600x1000")
    ap.add_argument("--colors", type=int, default=256, help="palette PNG of N colours; 0: RGB")
    ap.add_argument("--rerun", default=str(Path(sys.executable).parent / "rerun"))
    ap.add_argument("--chromium", default=shutil.which("chromium") or "chromium")
    args = ap.parse_args()
    width, height = (int(v) for v in args.size.split("x"))
    grpc, web, devtools = free_port(), free_port(), free_port()
    procs: list[subprocess.Popen] = []
    profile = tempfile.mkdtemp(prefix="viewer-shot-")
    try:
        procs.append(
            subprocess.Popen(
                [
                    *(args.rerun, "--web-viewer", "--bind", "127.0.0.1", "--port", str(grpc)),
                    *("--web-viewer-port", str(web), str(args.recording)),
                ],
                stdout=subprocess.DEVNULL,
                stderr=subprocess.DEVNULL,
                start_new_session=True,  # its own process group: see stop()
            )
        )
        wait_port(web, 20.0)
        proxy = urllib.parse.quote(f"rerun+http://127.0.0.1:{grpc}/proxy", safe="")
        url = f"http://127.0.0.1:{web}/?url={proxy}"
        procs.append(
            subprocess.Popen(
                [
                    *(args.chromium, "--headless=new", "--no-sandbox", "--use-angle=swiftshader"),
                    *("--enable-unsafe-swiftshader", f"--window-size={width},{height}"),
                    *(f"--remote-debugging-port={devtools}", f"--user-data-dir={profile}", url),
                ],
                stdout=subprocess.DEVNULL,
                stderr=subprocess.DEVNULL,
                start_new_session=True,  # its own process group: see stop()
            )
        )
        wait_port(devtools, 20.0)
        time.sleep(args.wait)
        with urllib.request.urlopen(f"http://127.0.0.1:{devtools}/json") as r:
            pages = [p for p in json.load(r) if p.get("type") == "page"]
        dt = DevTools(pages[0]["webSocketDebuggerUrl"])
        shot = dt.call("Page.captureScreenshot", format="png")
        args.out.write_bytes(base64.b64decode(shot["data"]))
        if args.colors:
            # a screenshot of plots has few colours: a palette PNG is ~3× smaller
            from PIL import Image  # Pillow comes with matplotlib

            with Image.open(args.out) as im:
                small = im.convert("RGB").quantize(args.colors, method=Image.Quantize.FASTOCTREE)
            small.save(args.out, optimize=True)
        print(f"wrote {args.out}")
    finally:
        for p in reversed(procs):
            stop(p)
        shutil.rmtree(profile, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
