"""`citywalker serve-gps`: the phone GPS page over HTTPS, streaming fixes to the robot (see docs/deployment.md)."""

from __future__ import annotations

import sys
from pathlib import Path

from citywalker.cli.common import Stopwatch, add_command, pick


def register(sub) -> None:
    p = add_command(
        sub,
        "serve-gps",
        help="serve the phone GPS page (HTTPS, pairing token, QR code) and log every fix to CSV",
        example="citywalker serve-gps --port 8443 --log walk.csv   # then scan the QR code with the phone",
    )
    p.add_argument("--host", default="0.0.0.0", help="address to listen on (default: all interfaces)")
    p.add_argument("--port", type=int, default=8443, help="HTTPS port")
    p.add_argument("--token", default=None, help="pairing token the URL must carry (default: random)")
    p.add_argument(
        "--state-dir",
        type=Path,
        default=Path("~/.local/state/citywalker/gps"),
        help="where the self-signed certificate and default logs live",
    )
    p.add_argument("--log", type=Path, default=None, help="CSV log of fixes (default: STATE_DIR/logs/gps-<time>.csv)")
    p.add_argument("--public-host", default=None, help="address the phone reaches this machine at (default: detected)")
    p.add_argument("--max-skew", type=float, default=120.0, help="seconds a phone's timestamp may differ from ours")
    p.set_defaults(func=run)


def run(args) -> int:
    from citywalker.deploy.gps_server import GpsServer, print_qr

    watch = Stopwatch()
    server = GpsServer(**pick(args, "host", "port", "token", "state_dir", "max_skew", "public_host", log_path="log"))

    def ready(srv: GpsServer) -> None:
        print_qr(srv.url)
        print(
            "open the URL on the phone (accept the self-signed certificate once), allow location; Ctrl-C stops",
            file=sys.stderr,
        )

    server.run(on_ready=ready)
    s = server.store
    print(f"serve-gps: {s.accepted} fixes accepted, {s.refused} refused, logged to {server.log_path} in {watch}")
    return 0
