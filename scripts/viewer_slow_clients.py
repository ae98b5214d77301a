"""How stalled viewer clients affect a fresh one: `python scripts/viewer_slow_clients.py`.

Starts the viser viewer (``dynamic2-compact``, CFP, playing in a loop), opens N stalled clients
(TCP connections that complete the websocket handshake and then never read, so the server's
sends to them back up), and counts the bytes a fresh websocket client receives in the next
``--seconds``; N from ``--stalled``, each measured ``--repeats`` times. Prints one line per
measurement (docs/reliability.md quotes them).
"""

from __future__ import annotations

import argparse
import socket
import time

import viser
from websockets.sync.client import connect

from icf_jax.viz.app import Viewer


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _stalled_client(port: int, protocol: str) -> socket.socket:
    s = socket.create_connection(("127.0.0.1", port))
    s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
    s.sendall(
        (
            "GET / HTTP/1.1\r\nHost: 127.0.0.1\r\nUpgrade: websocket\r\nConnection: Upgrade\r\n"
            "Sec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\nSec-WebSocket-Version: 13\r\n"
            f"Sec-WebSocket-Protocol: {protocol}\r\n\r\n"
        ).encode()
    )
    return s


def _fresh_bytes(url: str, protocol: str, seconds: float) -> int:
    got = 0
    with connect(url, subprotocols=[protocol], max_size=None) as ws:  # type: ignore[list-item]
        end = time.time() + seconds
        while time.time() < end:
            try:
                got += len(ws.recv(timeout=0.5))
            except TimeoutError:
                continue
    return got


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--stalled", type=int, nargs="+", default=[0, 30, 60])
    parser.add_argument("--repeats", type=int, default=2)
    parser.add_argument("--seconds", type=float, default=8.0)
    args = parser.parse_args()
    viewer = Viewer("dynamic2-compact", "cfp", port=_free_port(), agents=6, repeat=True)
    protocol = f"viser-v{viser.__version__}"
    url = f"ws://127.0.0.1:{viewer.port}"
    stalled: list[socket.socket] = []
    try:
        time.sleep(5.0)  # the first frames (compilation)
        for n in sorted(args.stalled):
            while len(stalled) < n:
                stalled.append(_stalled_client(viewer.port, protocol))
            time.sleep(4.0)
            for _ in range(args.repeats):
                got = _fresh_bytes(url, protocol, args.seconds)
                print(f"{n} stalled clients: a fresh client received {got / 1e6:.2f} MB in "
                      f"{args.seconds:.0f} s", flush=True)  # fmt: skip
    finally:
        for s in stalled:
            s.close()
        viewer.stop()


if __name__ == "__main__":
    main()
