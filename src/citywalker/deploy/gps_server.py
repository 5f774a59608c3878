"""Phone GPS for the robot: an HTTPS page that streams the phone's position fixes to the runtime, live.

The phone opens `https://<robot>:<port>/?token=<token>` (the URL is printed as a QR code). The page asks for
location (`watchPosition`, high accuracy) and device orientation and sends each fix over a WebSocket (falling back
to POST). Browsers only give location to secure pages, so the server speaks HTTPS with a self-signed certificate
made on first run and kept in `state_dir`. Every request must carry the pairing token; fixes are validated
(types, ranges, timestamps) and malformed ones are refused with a reason without disturbing the server; every
accepted fix is appended to a CSV log in the reference project's column order.

The runtime reads the latest fix from a `FixStore` (same process: `GpsServer.start()` runs the server in a
background thread) or from `GpsClient` (another process, polling `/latest`). Fixes are stamped `t` = the server's
`time.time()` on arrival, the clock the robot runs on; the phone's own timestamp is kept as `timestamp`.
"""

from __future__ import annotations

import asyncio
import contextlib
import csv
import datetime as dt
import hmac
import ipaddress
import json
import math
import secrets
import socket
import ssl
import threading
import time
import urllib.request
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

from citywalker.errors import CitywalkerError

STATIC = Path(__file__).with_name("static")

# The reference project's GPS CSV order (REFERENCE.md §4: `timestamp, lat, lon, accuracy, altitude, …`), then ours.
CSV_COLUMNS = (
    "timestamp",
    "lat",
    "lon",
    "accuracy",
    "altitude",
    "altitude_accuracy",
    "heading",
    "speed",
    "compass",
    "received",
)

MAX_MESSAGE_BYTES = 4096


class FixError(CitywalkerError, ValueError):
    """A fix that is refused; the message says which field and why."""


@dataclass(frozen=True)
class PhoneFix:
    """One accepted position fix.

    Attributes:
        t: seconds (server `time.time()`) when the fix arrived — the runtime's clock.
        timestamp: seconds since the Unix epoch when the phone took the fix (W3C `position.timestamp` / 1000).
        lat, lon: WGS-84 degrees.
        accuracy: metres, confidence radius of (lat, lon) as the browser reports it (phones: ~68 %).
        altitude, altitude_accuracy: metres or None.
        heading: degrees clockwise from true north of the direction of travel, or None (phone not moving).
        speed: m/s or None.
        compass: degrees clockwise from north the phone faces (device orientation), or None.
    """

    t: float
    timestamp: float
    lat: float
    lon: float
    accuracy: float
    altitude: float | None = None
    altitude_accuracy: float | None = None
    heading: float | None = None
    speed: float | None = None
    compass: float | None = None

    def csv_row(self) -> list[str]:
        values = {**asdict(self), "received": self.t}
        return ["" if values[k] is None else repr(float(values[k])) for k in CSV_COLUMNS]


def _number(data: dict, key: str, lo: float, hi: float, required: bool) -> float | None:
    v = data.get(key)
    if v is None:
        if required:
            raise FixError(f"missing field {key!r}")
        return None
    if isinstance(v, bool) or not isinstance(v, int | float):
        raise FixError(f"{key!r} must be a number, got {type(v).__name__}")
    v = float(v)
    if not math.isfinite(v) or not lo <= v <= hi:
        raise FixError(f"{key!r} = {v} is outside [{lo}, {hi}]")
    return v


def validate_fix(data: Any, received: float, last_timestamp: float | None = None, max_skew: float = 120.0) -> PhoneFix:
    """Check a fix sent by the page (JSON object: `timestamp` ms since epoch, `lat`, `lon`, `accuracy`, and
    optional `altitude`, `altitudeAccuracy`, `heading`, `speed`, `compass`).

    Refused: a non-object, missing or non-numeric required fields, values out of range, a phone timestamp more
    than `max_skew` seconds away from the server clock, or one not after `last_timestamp` (out of order or
    repeated on the same connection).
    """
    if not isinstance(data, dict):
        raise FixError(f"a fix must be a JSON object, got {type(data).__name__}")
    ts_ms = _number(data, "timestamp", 0.0, 1e15, True)
    lat = _number(data, "lat", -90.0, 90.0, True)
    lon = _number(data, "lon", -180.0, 180.0, True)
    accuracy = _number(data, "accuracy", 0.0, 1e5, True)
    fix = PhoneFix(
        t=received,
        timestamp=ts_ms / 1000.0,
        lat=lat,
        lon=lon,
        accuracy=accuracy,
        altitude=_number(data, "altitude", -1000.0, 1e5, False),
        altitude_accuracy=_number(data, "altitudeAccuracy", 0.0, 1e5, False),
        heading=_number(data, "heading", 0.0, 360.0, False),
        speed=_number(data, "speed", 0.0, 1000.0, False),
        compass=_number(data, "compass", 0.0, 360.0, False),
    )
    if abs(fix.timestamp - received) > max_skew:
        raise FixError(
            f"timestamp {fix.timestamp:.3f} is {fix.timestamp - received:+.1f} s from the server clock "
            f"(limit ±{max_skew:g} s); check the phone's clock"
        )
    if last_timestamp is not None and fix.timestamp <= last_timestamp:
        raise FixError(f"timestamp {fix.timestamp:.3f} is not after the previous fix ({last_timestamp:.3f})")
    return fix


class FixStore:
    """Thread-safe holder of the latest fix, with counters; the in-process provider the runtime reads."""

    def __init__(self) -> None:
        self._lock = threading.Condition()
        self._latest: PhoneFix | None = None
        self.accepted = 0
        self.refused = 0

    def put(self, fix: PhoneFix) -> int:
        with self._lock:
            self._latest = fix if self._latest is None or fix.t >= self._latest.t else self._latest
            self.accepted += 1
            self._lock.notify_all()
            return self.accepted

    def refuse(self) -> None:
        with self._lock:
            self.refused += 1

    def latest(self) -> PhoneFix | None:
        """The most recently received fix, or None."""
        with self._lock:
            return self._latest

    def wait(self, count: int, timeout: float) -> bool:
        """Block until at least `count` fixes were accepted; False on timeout."""
        with self._lock:
            return self._lock.wait_for(lambda: self.accepted >= count, timeout)


class FixLog:
    """Appends accepted fixes to a CSV file (header once); each row is flushed so a crash loses nothing."""

    def __init__(self, path: str | Path):
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        new = not self.path.exists() or self.path.stat().st_size == 0
        self._f = open(self.path, "a", newline="")  # noqa: SIM115  (held open for the server's lifetime)
        self._w = csv.writer(self._f)
        if new:
            self._w.writerow(CSV_COLUMNS)
            self._f.flush()

    def write(self, fix: PhoneFix) -> None:
        self._w.writerow(fix.csv_row())
        self._f.flush()

    def close(self) -> None:
        self._f.close()


# --------------------------------------------------------------------------------------------- certificate


def local_ip() -> str:
    """This machine's address on its default route (no packet is sent), else 127.0.0.1."""
    with contextlib.suppress(OSError), socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.connect(("10.254.254.254", 1))
        return s.getsockname()[0]
    return "127.0.0.1"


def ensure_certificate(state_dir: str | Path, hosts: list[str]) -> tuple[Path, Path]:
    """A self-signed certificate (cert.pem, key.pem in `state_dir`) valid for `hosts` + localhost; made on first
    run and re-made when a host is not covered. Returns (cert path, key path)."""
    from cryptography import x509
    from cryptography.hazmat.primitives import hashes, serialization
    from cryptography.hazmat.primitives.asymmetric import ec
    from cryptography.x509.oid import NameOID

    state_dir = Path(state_dir)
    cert_path, key_path = state_dir / "cert.pem", state_dir / "key.pem"
    names = sorted({"localhost", "127.0.0.1", *hosts} - {"0.0.0.0", "::", ""})
    if cert_path.exists() and key_path.exists():
        cert = x509.load_pem_x509_certificate(cert_path.read_bytes())
        san = cert.extensions.get_extension_for_class(x509.SubjectAlternativeName).value
        have = {str(v) for v in san.get_values_for_type(x509.IPAddress)} | set(san.get_values_for_type(x509.DNSName))
        not_after = cert.not_valid_after_utc
        if set(names) <= have and not_after > dt.datetime.now(dt.timezone.utc) + dt.timedelta(days=1):
            return cert_path, key_path
    alt: list[x509.GeneralName] = []
    for n in names:
        try:
            alt.append(x509.IPAddress(ipaddress.ip_address(n)))
        except ValueError:
            alt.append(x509.DNSName(n))
    key = ec.generate_private_key(ec.SECP256R1())
    subject = x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, "citywalker serve-gps")])
    now = dt.datetime.now(dt.timezone.utc)
    cert = (
        x509.CertificateBuilder()
        .subject_name(subject)
        .issuer_name(subject)
        .public_key(key.public_key())
        .serial_number(x509.random_serial_number())
        .not_valid_before(now - dt.timedelta(minutes=5))
        .not_valid_after(now + dt.timedelta(days=825))
        .add_extension(x509.SubjectAlternativeName(alt), critical=False)
        .add_extension(x509.BasicConstraints(ca=False, path_length=None), critical=True)
        .sign(key, hashes.SHA256())
    )
    state_dir.mkdir(parents=True, exist_ok=True)
    from citywalker.atomic import atomic_path

    with atomic_path(key_path) as tmp:
        tmp.write_bytes(
            key.private_bytes(
                serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8, serialization.NoEncryption()
            )
        )
        tmp.chmod(0o600)
    with atomic_path(cert_path) as tmp:
        tmp.write_bytes(cert.public_bytes(serialization.Encoding.PEM))
    return cert_path, key_path


# --------------------------------------------------------------------------------------------- server


class GpsServer:
    """The aiohttp app serving the page, the WebSocket `/ws`, `POST /fix` and `GET /latest`.

    `run()` blocks (the CLI); `start()` / `stop()` run it in a background thread so the runtime in the same
    process reads `store.latest()`. `port=0` picks a free port (see `port` after start).
    """

    def __init__(
        self,
        host: str = "0.0.0.0",
        port: int = 8443,
        token: str | None = None,
        state_dir: str | Path = "~/.local/state/citywalker/gps",
        log_path: str | Path | None = None,
        tls: bool = True,
        max_skew: float = 120.0,
        public_host: str | None = None,
    ):
        from aiohttp import web  # noqa: F401  (fail early with the import error)

        self.host, self.port, self.tls, self.max_skew = host, port, tls, max_skew
        self.token = token or secrets.token_urlsafe(12)
        self.state_dir = Path(state_dir).expanduser()
        stamp = time.strftime("%Y%m%d-%H%M%S")
        self.log_path = Path(log_path) if log_path else self.state_dir / "logs" / f"gps-{stamp}.csv"
        self.public_host = public_host or (local_ip() if host in ("0.0.0.0", "::") else host)
        self.store = FixStore()
        self.log: FixLog | None = None
        self._post_last: float | None = None
        self._thread: threading.Thread | None = None
        self._loop: asyncio.AbstractEventLoop | None = None
        self._runner = None
        self._ready = threading.Event()
        self._error: BaseException | None = None

    @property
    def url(self) -> str:
        scheme = "https" if self.tls else "http"
        return f"{scheme}://{self.public_host}:{self.port}/?token={self.token}"

    def ssl_context(self) -> ssl.SSLContext | None:
        if not self.tls:
            return None
        cert, key = ensure_certificate(self.state_dir, [self.public_host, self.host])
        ctx = ssl.create_default_context(ssl.Purpose.CLIENT_AUTH)
        ctx.load_cert_chain(cert, key)
        return ctx

    # ---- request handling

    def _authorised(self, request) -> bool:
        return hmac.compare_digest(request.query.get("token", "").encode(), self.token.encode())

    def _accept(self, data: Any, last: float | None) -> PhoneFix:
        try:
            fix = validate_fix(data, time.time(), last, self.max_skew)
        except FixError:
            self.store.refuse()
            raise
        self.log.write(fix)
        self.store.put(fix)
        return fix

    def build_app(self):
        from aiohttp import WSMsgType, web

        @web.middleware
        async def require_token(request, handler):
            if not self._authorised(request):
                raise web.HTTPForbidden(text="missing or wrong pairing token: open the URL printed by serve-gps\n")
            return await handler(request)

        async def page(request):
            return web.FileResponse(STATIC / "index.html", headers={"Cache-Control": "no-store"})

        async def latest(request):
            fix = self.store.latest()
            return web.json_response(None if fix is None else asdict(fix))

        async def post_fix(request):
            try:
                data = json.loads(await request.text())
            except (json.JSONDecodeError, UnicodeDecodeError):
                self.store.refuse()
                return web.json_response({"ok": False, "error": "body is not JSON"}, status=400)
            try:
                fix = self._accept(data, self._post_last)
            except FixError as e:
                return web.json_response({"ok": False, "error": str(e)}, status=400)
            self._post_last = fix.timestamp
            return web.json_response({"ok": True, "seq": data.get("seq")})

        async def websocket(request):
            ws = web.WebSocketResponse(max_msg_size=MAX_MESSAGE_BYTES, heartbeat=20.0)
            await ws.prepare(request)
            last: float | None = None
            async for msg in ws:
                if msg.type != WSMsgType.TEXT:
                    if msg.type == WSMsgType.ERROR:
                        break
                    self.store.refuse()
                    await ws.send_json({"ok": False, "error": "send fixes as JSON text messages"})
                    continue
                seq = None
                try:
                    data = json.loads(msg.data)
                    seq = data.get("seq") if isinstance(data, dict) else None
                    fix = self._accept(data, last)
                except json.JSONDecodeError:
                    self.store.refuse()
                    await ws.send_json({"ok": False, "error": "message is not JSON"})
                    continue
                except FixError as e:
                    await ws.send_json({"ok": False, "seq": seq, "error": str(e)})
                    continue
                last = fix.timestamp
                await ws.send_json({"ok": True, "seq": seq, "n": self.store.accepted})
            return ws

        app = web.Application(middlewares=[require_token], client_max_size=MAX_MESSAGE_BYTES)
        app.router.add_get("/", page)
        app.router.add_get("/latest", latest)
        app.router.add_post("/fix", post_fix)
        app.router.add_get("/ws", websocket)
        return app

    # ---- running

    async def _serve(self) -> None:
        from aiohttp import web

        self.log = FixLog(self.log_path)
        self._runner = web.AppRunner(self.build_app(), access_log=None)
        await self._runner.setup()
        site = web.TCPSite(self._runner, self.host, self.port, ssl_context=self.ssl_context())
        await site.start()
        if self.port == 0:
            self.port = site._server.sockets[0].getsockname()[1]

    async def _shutdown(self) -> None:
        if self._runner is not None:
            await self._runner.cleanup()
        if self.log is not None:
            self.log.close()

    def run(self, on_ready=None) -> None:
        """Serve until interrupted (Ctrl-C or SIGTERM); `on_ready(self)` is called once listening."""
        import signal

        loop = asyncio.new_event_loop()
        try:
            loop.run_until_complete(self._serve())
            for sig in (signal.SIGINT, signal.SIGTERM):
                with contextlib.suppress(NotImplementedError, RuntimeError):
                    loop.add_signal_handler(sig, loop.stop)
            if on_ready:
                on_ready(self)
            loop.run_forever()
        except KeyboardInterrupt:
            pass
        finally:
            loop.run_until_complete(self._shutdown())
            loop.close()

    def start(self, timeout: float = 10.0) -> GpsServer:
        """Serve in a background thread; returns once listening (raises what the server raised, if it failed)."""

        def target() -> None:
            self._loop = asyncio.new_event_loop()
            try:
                self._loop.run_until_complete(self._serve())
            except BaseException as e:  # reported to the caller of start()
                self._error = e
                self._ready.set()
                return
            self._ready.set()
            self._loop.run_forever()
            self._loop.run_until_complete(self._shutdown())
            self._loop.close()

        self._thread = threading.Thread(target=target, name="citywalker-gps-server", daemon=True)
        self._thread.start()
        if not self._ready.wait(timeout):
            raise TimeoutError(f"GPS server did not start within {timeout} s")
        if self._error is not None:
            raise self._error
        return self

    def stop(self) -> None:
        if self._loop is not None and self._thread is not None and self._thread.is_alive():
            self._loop.call_soon_threadsafe(self._loop.stop)
            self._thread.join(timeout=10)

    def __enter__(self) -> GpsServer:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()


def print_qr(url: str, out=None) -> None:
    """The URL as an ASCII QR code (for the phone's camera) followed by the URL itself."""
    import sys

    import qrcode

    out = out or sys.stdout
    qr = qrcode.QRCode(border=1)
    qr.add_data(url)
    qr.make(fit=True)
    qr.print_ascii(out=out, invert=True)
    print(url, file=out)


class GpsClient:
    """The runtime's view of a server in another process: `latest()` polls `GET /latest`.

    `cafile` pins the server's self-signed certificate (its `cert.pem`); without it, certificate checks are
    off (the token still authenticates the phone, and the link is loopback or the robot's own network).
    """

    def __init__(self, base_url: str, token: str, cafile: str | Path | None = None, timeout: float = 1.0):
        self.url = f"{base_url.rstrip('/')}/latest?token={token}"
        self.timeout = timeout
        if cafile:
            self.ctx = ssl.create_default_context(cafile=str(cafile))
        else:
            self.ctx = ssl.create_default_context()
            self.ctx.check_hostname = False
            self.ctx.verify_mode = ssl.CERT_NONE

    def latest(self) -> PhoneFix | None:
        with urllib.request.urlopen(self.url, timeout=self.timeout, context=self.ctx) as r:
            data = json.loads(r.read())
        return None if data is None else PhoneFix(**data)
