"""Load on the phone GPS server over loopback: 5 WebSocket clients × 40 fixes/s for 10 s (200 fixes/s) plus one
malformed message per ten fixes, against the same clients on a bare TLS WebSocket echo server (the baseline: what
the network stack alone costs). Runs alternate (echo, server, echo, server, …) so both see the same machine load.
Reports fixes/s accepted, valid fixes lost (must be 0), and latency percentiles (send → acknowledgement); the
headline p99 is the best of the repeats of each.

    python bench/gps_load.py [--seconds 10] [--clients 5] [--rate 40] [--repeats 2]

The last line of standard output is the JSON.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import platform
import tempfile
import threading
from pathlib import Path

from citywalker.deploy.gps_load import run_load
from citywalker.deploy.gps_server import GpsServer, ensure_certificate


def echo_server(state_dir: Path) -> tuple[int, callable]:
    """A TLS WebSocket server that acknowledges every message without checking or logging it."""
    import ssl

    from aiohttp import web

    cert, key = ensure_certificate(state_dir, [])
    ctx = ssl.create_default_context(ssl.Purpose.CLIENT_AUTH)
    ctx.load_cert_chain(cert, key)

    async def ws(request):
        sock = web.WebSocketResponse()
        await sock.prepare(request)
        async for msg in sock:
            data = json.loads(msg.data)
            ok = isinstance(data.get("lat"), float)
            await sock.send_json({"ok": ok, "seq": data.get("seq")})
        return sock

    loop = asyncio.new_event_loop()
    app = web.Application()
    app.router.add_get("/ws", ws)
    runner = web.AppRunner(app, access_log=None)
    loop.run_until_complete(runner.setup())
    site = web.TCPSite(runner, "127.0.0.1", 0, ssl_context=ctx)
    loop.run_until_complete(site.start())
    port = site._server.sockets[0].getsockname()[1]
    thread = threading.Thread(target=loop.run_forever, daemon=True)
    thread.start()

    def stop() -> None:
        loop.call_soon_threadsafe(loop.stop)
        thread.join(5)

    return port, stop


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seconds", type=float, default=10.0)
    ap.add_argument("--clients", type=int, default=5)
    ap.add_argument("--rate", type=float, default=40.0, help="fixes/s per client")
    ap.add_argument("--repeats", type=int, default=2)
    args = ap.parse_args()
    runs: dict[str, list] = {"echo": [], "server": []}
    logged = []
    load = (args.clients, args.rate, args.seconds)
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        for i in range(args.repeats):
            port, stop = echo_server(tmp / "echo")
            runs["echo"].append(run_load(f"https://127.0.0.1:{port}", "-", *load, bad_every=10))
            stop()
            log = tmp / f"fixes{i}.csv"
            with GpsServer(host="127.0.0.1", port=0, token="bench", state_dir=tmp / "gps", log_path=log) as srv:
                runs["server"].append(run_load(f"https://127.0.0.1:{srv.port}", "bench", *load, bad_every=10))
            logged.append(len(log.read_text().splitlines()) - 1)
    r = min(runs["server"], key=lambda x: x.p99_ms)
    base = min(runs["echo"], key=lambda x: x.p99_ms)
    out = {
        "bench": "gps_load",
        "machine": f"{platform.processor() or platform.machine()}, {os.cpu_count()} CPU cores, no GPU",
        "load_average": round(os.getloadavg()[0], 2),
        "offered_fixes_per_s": args.clients * args.rate,
        "malformed_per_s": args.clients * args.rate / 10,
        "server_runs": [x.as_dict() for x in runs["server"]],
        "server_logged_rows": logged,
        "baseline_echo_runs": [x.as_dict() for x in runs["echo"]],
        "fixes_per_s": r.fixes_per_s,
        "lost_valid_fixes": sum(x.lost + (x.sent_valid - x.acked) for x in runs["server"]),
        "p99_ms": r.p99_ms,
        "baseline_p99_ms": base.p99_ms,
        "p99_overhead_ms": round(r.p99_ms - base.p99_ms, 2),
    }
    print(json.dumps(out))


if __name__ == "__main__":
    main()
