"""A userspace link impairment: a TCP relay that delays every byte and stalls for "lost" segments.

``python -m app.campaign.relay --listen PORT --to HOST:PORT`` accepts TCP connections on 127.0.0.1:PORT
and relays each to HOST:PORT, both directions. JSON lines on stdin change the impairment at any time:
``{"delay_ms": 30, "loss": 0.01, "seed": 7}``. It prints ``ready`` on stdout once it listens.

Why TCP and not datagrams: NeedleGuide's sessions only use explicit ``tcp/`` (or ``tls/``) endpoints
(:mod:`app.bus.endpoints`), so the link to impair is a TCP one, and TCP cannot lose bytes: a segment lost
on the wire reaches the application late, after a retransmission, and holds up everything behind it. So
``delay_ms`` is the one-way delay of every chunk read, and a chunk "lost" with probability ``loss`` is
delivered ``FAST_RETRANSMIT_S`` plus one round trip later than it would have been, with every later chunk
behind it (head-of-line blocking): what a fast retransmit on a lossy link does to a 1 kHz stream. The
kernel's netem does this at the packet level; it is not available on this machine (see
:func:`app.campaign.link.netem_status`).
"""

from __future__ import annotations

import argparse
import asyncio
import json
import random
import sys
from collections import deque
from dataclasses import dataclass

__all__ = ["FAST_RETRANSMIT_S", "Impairment", "main"]

FAST_RETRANSMIT_S = 0.003  # [s] three duplicate ACKs of a 1 kHz stream before the sender retransmits
CHUNK_BYTES = 65536


@dataclass
class Impairment:
    delay_s: float = 0.0
    loss: float = 0.0
    rng: random.Random = random.Random(0)  # noqa: RUF009 - one generator per relay, reseeded by "seed"

    def due(self, now_s: float) -> float:
        """When a chunk read at ``now_s`` may be written on."""
        extra = 0.0
        if self.loss > 0.0 and self.rng.random() < self.loss:
            extra = FAST_RETRANSMIT_S + 2.0 * self.delay_s
        return now_s + self.delay_s + extra


async def _pump(reader: asyncio.StreamReader, writer: asyncio.StreamWriter, impairment: Impairment) -> None:
    loop = asyncio.get_running_loop()
    queue: deque[tuple[float, bytes]] = deque()
    arrived = asyncio.Event()
    done = False

    async def read() -> None:
        nonlocal done
        last_due = 0.0
        try:
            while chunk := await reader.read(CHUNK_BYTES):
                last_due = max(last_due, impairment.due(loop.time()))  # in order: nothing overtakes a stall
                queue.append((last_due, chunk))
                arrived.set()
        except (ConnectionError, OSError):
            pass
        done = True
        arrived.set()

    reading = asyncio.ensure_future(read())
    try:
        while True:
            if not queue:
                if done:
                    break
                arrived.clear()
                await arrived.wait()
                continue
            wait = queue[0][0] - loop.time()
            if wait > 0:
                await asyncio.sleep(wait)
            now = loop.time()
            batch = []
            while queue and queue[0][0] <= now:  # everything due goes out in one write
                batch.append(queue.popleft()[1])
            writer.write(b"".join(batch))
            await writer.drain()
    except (ConnectionError, OSError):
        pass
    finally:
        reading.cancel()
        writer.close()


async def _serve(listen_port: int, host: str, port: int, impairment: Impairment) -> None:
    async def handle(client_reader: asyncio.StreamReader, client_writer: asyncio.StreamWriter) -> None:
        try:
            up_reader, up_writer = await asyncio.open_connection(host, port)
        except OSError:
            client_writer.close()
            return
        await asyncio.gather(_pump(client_reader, up_writer, impairment), _pump(up_reader, client_writer, impairment))

    server = await asyncio.start_server(handle, "127.0.0.1", listen_port)
    loop = asyncio.get_running_loop()
    stdin = asyncio.StreamReader()
    await loop.connect_read_pipe(lambda: asyncio.StreamReaderProtocol(stdin), sys.stdin)
    print("ready", flush=True)
    async with server:
        while line := await stdin.readline():
            try:
                change = json.loads(line)
                impairment.delay_s = max(0.0, float(change.get("delay_ms", 1e3 * impairment.delay_s)) / 1e3)
                impairment.loss = min(1.0, max(0.0, float(change.get("loss", impairment.loss))))
                if "seed" in change:
                    impairment.rng = random.Random(int(change["seed"]))
                print(f"impairment delay {1e3 * impairment.delay_s:g} ms, loss {impairment.loss:g}", flush=True)
            except (ValueError, TypeError, AttributeError) as exc:
                print(f"refused {line!r}: {exc}", file=sys.stderr, flush=True)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m app.campaign.relay", description=__doc__.splitlines()[0])
    parser.add_argument("--listen", type=int, required=True, metavar="PORT")
    parser.add_argument("--to", required=True, metavar="HOST:PORT")
    args = parser.parse_args(argv)
    host, _, port = args.to.rpartition(":")
    asyncio.run(_serve(args.listen, host, int(port), Impairment()))  # ends when stdin closes
    return 0


if __name__ == "__main__":
    sys.exit(main())
