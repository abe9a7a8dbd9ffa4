"""A minimal Foxglove WebSocket client (the ``websockets`` package, not the Foxglove SDK): for checking the live view
and benchmarking it (``tests/test_live.py``, ``bench/bench_live.py``).

It speaks the part of Foxglove's WebSocket protocol a viewer needs: the server's ``serverInfo`` and ``advertise``
messages (JSON), a ``subscribe`` to the advertised channels, and the binary message-data frames (opcode 1, uint32
subscription id, uint64 log time, payload). ``websockets`` is a test dependency (``pip install -e .[test]``).
"""

from __future__ import annotations

import asyncio
import json
import struct
import threading
import time
from typing import Any

#: foxglove-sdk 0.30 accepts "foxglove.sdk.v1"; older servers "foxglove.websocket.v1" (the same messages).
SUBPROTOCOLS = ["foxglove.sdk.v1", "foxglove.websocket.v1"]


class FoxgloveClient:
    """A Foxglove WebSocket client on its own thread: subscribes to every advertised channel (``topics``: only those)
    and keeps each message (topic -> [(log_time, payload, receive time)]). ``stalled``: subscribes, then never reads
    again (its socket fills up)."""

    def __init__(self, url: str, topics: set[str] | None = None, stalled: bool = False) -> None:
        import websockets  # noqa: F401  (fail here, on the caller's thread, when it is missing)

        self.url, self.wanted, self.stalled = url, topics, stalled
        self.advertised: dict[str, dict[str, Any]] = {}
        self.messages: dict[str, list[tuple[int, bytes, float]]] = {}
        self.subprotocol: str | None = None
        self.subscribed = threading.Event()
        self._stop = threading.Event()
        self.error: BaseException | None = None
        self.closed_by_server = False
        self._thread = threading.Thread(target=lambda: asyncio.run(self._main()), daemon=True)
        self._thread.start()

    async def _main(self) -> None:
        import websockets
        from websockets.typing import Subprotocol

        try:
            for _ in range(200):  # the server may still be starting (vsp run --live in another thread)
                try:
                    ws = await websockets.connect(self.url, subprotocols=[Subprotocol(p) for p in SUBPROTOCOLS],
                                                  max_size=None, max_queue=1 if self.stalled else 64)
                    break
                except OSError:
                    await asyncio.sleep(0.05)
            else:
                raise ConnectionRefusedError(f"{self.url}: no server after 10 s")
            async with ws:
                self.subprotocol = ws.subprotocol
                subs: dict[int, str] = {}
                while not self._stop.is_set():
                    try:
                        m = await asyncio.wait_for(ws.recv(), 0.1)
                    except asyncio.TimeoutError:
                        continue
                    if isinstance(m, str):
                        j = json.loads(m)
                        if j.get("op") == "advertise":
                            new = []
                            for c in j["channels"]:
                                self.advertised[c["topic"]] = c
                                if self.wanted is None or c["topic"] in self.wanted:
                                    subs[len(subs) + 1] = c["topic"]
                                    new.append({"id": len(subs), "channelId": c["id"]})
                            await ws.send(json.dumps({"op": "subscribe", "subscriptions": new}))
                            self.subscribed.set()
                            if self.stalled:
                                while not self._stop.is_set():
                                    await asyncio.sleep(0.05)
                                ws.transport.abort()  # no closing handshake through a full socket
                                return
                    elif m[0] == 1:  # message data: opcode, subscription id, log time, payload
                        _, sub, t = struct.unpack_from("<BIQ", m)
                        self.messages.setdefault(subs[sub], []).append((t, bytes(m[13:]), time.perf_counter()))
        except websockets.ConnectionClosedOK:
            self.closed_by_server = True
        except BaseException as e:  # noqa: BLE001  (seen by the test)
            self.error = e

    def close(self) -> None:
        """Disconnect and end the client's thread."""
        self._stop.set()
        self._thread.join(10)

    def count(self, topic: str) -> int:
        """Messages received on ``topic``."""
        return len(self.messages.get(topic, []))
