"""A bounded loopback load test of the GPS server: several WebSocket clients stream fixes at a fixed rate.

Each client sends fixes with increasing timestamps and a sequence number, paced at `rate` fixes/s, without
waiting for replies, and records the time from sending a fix to receiving its acknowledgement. Optionally each
`bad_every`-th fix is followed by an extra malformed message, to check that refusals do not disturb the valid
stream.
"""

from __future__ import annotations

import asyncio
import json
import time
from dataclasses import dataclass

import numpy as np


@dataclass
class LoadResult:
    """Counts and latencies (milliseconds, send → acknowledgement) of a load run."""

    clients: int
    seconds: float
    sent_valid: int
    sent_bad: int
    acked: int
    refused: int
    lost: int
    fixes_per_s: float
    p50_ms: float
    p99_ms: float
    max_ms: float

    def as_dict(self) -> dict:
        return dict(self.__dict__)


async def _client(url: str, token: str, rate: float, seconds: float, idx: int, bad_every: int) -> dict:
    import aiohttp

    sent: dict[int, float] = {}
    lat_ms: list[float] = []
    stats = {"bad": 0, "refused": 0, "acked": 0}
    async with aiohttp.ClientSession() as session, session.ws_connect(f"{url}/ws?token={token}", ssl=False) as ws:

        async def receive() -> None:
            async for msg in ws:
                r = json.loads(msg.data)
                if r.get("ok"):
                    lat_ms.append((time.perf_counter() - sent.pop(r["seq"])) * 1000.0)
                    stats["acked"] += 1
                else:
                    stats["refused"] += 1

        reader = asyncio.create_task(receive())
        t0 = time.perf_counter()
        n = int(rate * seconds)
        last_ms = 0.0
        for i in range(n):
            delay = t0 + i / rate - time.perf_counter()
            if delay > 0:
                await asyncio.sleep(delay)
            ts = max(time.time() * 1000.0, last_ms + 1.0)
            last_ms = ts
            fix = {"seq": i, "timestamp": ts, "lat": 40.73 + 1e-5 * idx, "lon": -73.98 + 1e-7 * i, "accuracy": 4.0}
            sent[i] = time.perf_counter()
            await ws.send_str(json.dumps(fix))
            if bad_every and i % bad_every == bad_every - 1:  # an extra malformed message
                await ws.send_str(json.dumps({"seq": -1, "lat": "north", "lon": 200}))
                stats["bad"] += 1
        deadline = time.perf_counter() + 10.0  # replies still due after the last send
        while (sent or stats["refused"] < stats["bad"]) and time.perf_counter() < deadline:
            await asyncio.sleep(0.002)
        reader.cancel()
        await ws.close()
    return {"valid": n, "lost": len(sent), "lat_ms": lat_ms, **stats}


async def _run(url: str, token: str, clients: int, rate: float, seconds: float, bad_every: int) -> LoadResult:
    t0 = time.perf_counter()
    parts = await asyncio.gather(*[_client(url, token, rate, seconds, i, bad_every) for i in range(clients)])
    wall = time.perf_counter() - t0
    lat = np.array([x for p in parts for x in p["lat_ms"]]) if any(p["lat_ms"] for p in parts) else np.zeros(1)
    acked = sum(p["acked"] for p in parts)
    return LoadResult(
        clients=clients,
        seconds=round(wall, 3),
        sent_valid=sum(p["valid"] for p in parts),
        sent_bad=sum(p["bad"] for p in parts),
        acked=acked,
        refused=sum(p["refused"] for p in parts),
        lost=sum(p["lost"] for p in parts),
        fixes_per_s=round(acked / wall, 1),
        p50_ms=round(float(np.percentile(lat, 50)), 2),
        p99_ms=round(float(np.percentile(lat, 99)), 2),
        max_ms=round(float(lat.max()), 2),
    )


def run_load(
    base_url: str, token: str, clients: int = 5, rate: float = 40.0, seconds: float = 10.0, bad_every: int = 0
) -> LoadResult:
    """Stream `clients` × `rate` valid fixes/s for `seconds` to the server at `base_url` (e.g.
    https://127.0.0.1:8443), plus one malformed message per `bad_every` fixes (0: none)."""
    return asyncio.run(_run(base_url.rstrip("/"), token, clients, rate, seconds, bad_every))
