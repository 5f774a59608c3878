"""The phone GPS server: validation, pairing token, CSV log, certificate, a real Chromium page, and load."""

import asyncio
import csv
import json
import math
import ssl
import time
import urllib.error
import urllib.request
from pathlib import Path

import pytest

from citywalker.deploy.fusion import GpsEstimator, Sensors
from citywalker.deploy.gps_load import run_load
from citywalker.deploy.gps_server import (
    CSV_COLUMNS,
    FixError,
    GpsClient,
    GpsServer,
    ensure_certificate,
    print_qr,
    validate_fix,
)
from citywalker.geometry import GeoReference

CHROMIUM = Path("/usr/bin/chromium")
CHROMIUM_ARGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
]


def good(**kw):
    return {"timestamp": time.time() * 1000, "lat": 40.73, "lon": -73.98, "accuracy": 5.0, **kw}


def test_validate_fix_accepts_good_and_names_the_bad_field():
    now = time.time()
    f = validate_fix(good(altitude=12.0, heading=None, speed=1.2, compass=90.0), now)
    assert (f.lat, f.lon, f.accuracy, f.altitude, f.heading, f.speed, f.compass) == (
        40.73,
        -73.98,
        5.0,
        12.0,
        None,
        1.2,
        90.0,
    )
    assert f.t == now and abs(f.timestamp - now) < 1
    cases = [
        ([1, 2], "JSON object"),
        ({k: v for k, v in good().items() if k != "lat"}, "missing field 'lat'"),
        (good(lat="40.7"), "'lat' must be a number"),
        (good(lat=True), "'lat' must be a number"),
        (good(lat=91.0), "outside"),
        (good(lon=-180.5), "outside"),
        (good(accuracy=-1.0), "outside"),
        (good(accuracy=float("nan")), "outside"),
        (good(speed=-2.0), "outside"),
        (good(timestamp=(now - 3600) * 1000), "from the server clock"),
    ]
    for data, needle in cases:
        with pytest.raises(FixError, match=needle):
            validate_fix(data, now)
    with pytest.raises(FixError, match="not after"):
        validate_fix(good(timestamp=now * 1000), now, last_timestamp=now)


@pytest.fixture()
def server(tmp_path):
    srv = GpsServer(
        host="127.0.0.1", port=0, token="pair-me", state_dir=tmp_path / "state", log_path=tmp_path / "g.csv"
    )
    srv.start()
    yield srv
    srv.stop()


def _insecure():
    ctx = ssl.create_default_context()
    ctx.check_hostname = False
    ctx.verify_mode = ssl.CERT_NONE
    return ctx


def _get(url):
    try:
        with urllib.request.urlopen(url, context=_insecure(), timeout=5) as r:
            return r.status, r.read()
    except urllib.error.HTTPError as e:
        return e.code, e.read()


def _post(url, body: bytes):
    """(status, decoded JSON reply or the raw text)."""
    req = urllib.request.Request(url, data=body, method="POST")
    try:
        with urllib.request.urlopen(req, context=_insecure(), timeout=5) as r:
            status, raw = r.status, r.read()
    except urllib.error.HTTPError as e:
        status, raw = e.code, e.read()
    try:
        return status, json.loads(raw)
    except json.JSONDecodeError:
        return status, raw.decode()


def test_token_is_required_everywhere(server):
    base = f"https://127.0.0.1:{server.port}"
    for path in ["/", "/latest", "/ws"]:
        assert _get(base + path)[0] == 403
        assert _get(base + path + "?token=wrong")[0] == 403
    status, body = _get(base + "/?token=pair-me")
    assert status == 200 and b"watchPosition" in body and b"enableHighAccuracy: true" in body
    assert _post(base + "/fix", json.dumps(good()).encode())[0] == 403
    assert server.store.accepted == 0


def test_malformed_fixes_are_refused_and_the_server_carries_on(server, tmp_path):
    url = f"https://127.0.0.1:{server.port}/fix?token=pair-me"
    assert _post(url, b"not json{")[0] == 400
    status, reply = _post(url, json.dumps(good(lat=123)).encode())
    assert status == 400 and "lat" in reply["error"]
    assert _post(url, b"x" * 10000)[0] == 413  # oversized bodies are cut off
    status, reply = _post(url, json.dumps(good(seq=7)).encode())
    assert status == 200 and reply == {"ok": True, "seq": 7}

    async def ws_session():
        import aiohttp

        async with (
            aiohttp.ClientSession() as s,
            s.ws_connect(f"https://127.0.0.1:{server.port}/ws?token=pair-me", ssl=False) as ws,
        ):
            replies = []
            for msg in ["{", json.dumps({"lat": 1}), json.dumps(good(seq=1, lat=40.74))]:
                await ws.send_str(msg)
                replies.append(await ws.receive_json())
            await ws.send_bytes(b"\x00\x01")
            replies.append(await ws.receive_json())
            return replies

    replies = asyncio.run(ws_session())
    assert [r["ok"] for r in replies] == [False, False, True, False]
    assert "timestamp" in replies[1]["error"] and replies[2]["seq"] == 1
    assert server.store.latest().lat == 40.74
    assert server.store.accepted == 2 and server.store.refused >= 5
    rows = list(csv.reader((tmp_path / "g.csv").read_text().splitlines()))
    assert tuple(rows[0]) == CSV_COLUMNS
    assert rows[0][:5] == ["timestamp", "lat", "lon", "accuracy", "altitude"]  # the reference's order
    assert len(rows) == 3 and float(rows[2][1]) == 40.74


def test_certificate_made_once_and_covers_the_hosts(tmp_path):
    from cryptography import x509

    cert, key = ensure_certificate(tmp_path, ["192.168.1.20"])
    first = cert.read_bytes()
    assert ensure_certificate(tmp_path, ["192.168.1.20"])[0].read_bytes() == first  # reused
    san = x509.load_pem_x509_certificate(first).extensions.get_extension_for_class(x509.SubjectAlternativeName)
    ips = {str(ip) for ip in san.value.get_values_for_type(x509.IPAddress)}
    assert {"127.0.0.1", "192.168.1.20"} <= ips
    assert (key.stat().st_mode & 0o777) == 0o600
    assert ensure_certificate(tmp_path, ["10.0.0.5"])[0].read_bytes() != first  # a new address: re-made


def test_qr_code_prints_the_url_and_decodes(capsys):
    import cv2
    import numpy as np

    url = "https://10.0.0.5:8443/?token=abc"
    print_qr(url)
    lines = capsys.readouterr().out.splitlines()
    assert lines[-1] == url
    # each character is two modules (top, bottom); drawn = light (inverted for dark terminals)
    halves = {"█": (1, 1), "▀": (1, 0), "▄": (0, 1), " ": (0, 0), "\xa0": (0, 0)}
    rows = [[halves[ch] for ch in line] for line in lines[:-1]]
    img = np.array([[c[k] for c in r] for r in rows for k in (0, 1)], dtype=np.uint8) * 255
    img = np.pad(img, 4, constant_values=255).repeat(8, 0).repeat(8, 1)
    decoded, _, _ = cv2.QRCodeDetector().detectAndDecode(img)
    assert decoded == url  # an independent decoder reads the terminal QR code back


def test_chromium_page_streams_a_fix_to_server_and_runtime(server, require):
    require(
        CHROMIUM.exists(), "/usr/bin/chromium is missing: install Debian's chromium package (scripts/setup.sh does)"
    )
    from playwright.sync_api import sync_playwright

    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=str(CHROMIUM), args=CHROMIUM_ARGS)
        try:
            ctx = browser.new_context(
                ignore_https_errors=True,
                geolocation={"latitude": 40.7306, "longitude": -73.9866, "accuracy": 4.0},
                permissions=["geolocation", "accelerometer", "gyroscope", "magnetometer"],
            )
            page = ctx.new_page()
            page.goto(server.url.replace(server.public_host, "127.0.0.1"))
            assert page.evaluate("window.isSecureContext")
            assert server.store.wait(1, timeout=20), "no fix reached the server"
            fix = server.store.latest()
            assert (fix.lat, fix.lon, fix.accuracy) == (40.7306, -73.9866, 4.0)
            # the phone turns to face west (absolute alpha 90° counter-clockwise from north), then moves
            page.evaluate(
                "window.dispatchEvent(new DeviceOrientationEvent('deviceorientation',"
                " {alpha: 90, beta: 0, gamma: 0, absolute: true}))"
            )
            page.wait_for_function("document.getElementById('cmp').textContent === '270°'", timeout=5000)
            ctx.set_geolocation({"latitude": 40.7312, "longitude": -73.9861, "accuracy": 3.0})
            assert server.store.wait(2, timeout=20)
            page.wait_for_function("document.getElementById('cnt').textContent.endsWith('/ 2')", timeout=10000)
        finally:
            browser.close()
    runtime_view = GpsClient(f"https://127.0.0.1:{server.port}", "pair-me", cafile=server.state_dir / "cert.pem")
    fix = runtime_view.latest()
    assert (fix.lat, fix.lon, fix.accuracy, fix.compass) == (40.7312, -73.9861, 3.0, 270.0)
    assert abs(fix.t - time.time()) < 60
    # and the runtime's pose estimate from it: 0.0006° north, 0.0005° east of the reference point
    geo = GeoReference(40.7306, -73.9866)
    pose = GpsEstimator(geo).update(Sensors(fix.t, fix, None, math.radians(fix.compass)))
    assert pose.north == pytest.approx(0.0006 * 111_034, abs=0.1)  # metres per degree of latitude at 40.73°
    assert pose.east == pytest.approx(0.0005 * 84_453, abs=0.1)  # and of longitude
    assert pose.heading == pytest.approx(1.5 * math.pi)


def test_loopback_load_loses_no_valid_fix(server, tmp_path):
    """5 clients × 40 fixes/s for 3 s plus a malformed message per 10 fixes (bench/gps_load.py: the full 10 s)."""
    r = run_load(f"https://127.0.0.1:{server.port}", "pair-me", clients=5, rate=40.0, seconds=3.0, bad_every=10)
    print(json.dumps(r.as_dict()))
    assert r.lost == 0 and r.acked == r.sent_valid == 600 and r.refused == r.sent_bad == 60
    assert server.store.accepted == 600
    assert len((tmp_path / "g.csv").read_text().splitlines()) == 601
    assert r.p99_ms < 250.0
