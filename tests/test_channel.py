"""The latest-value channel under a concurrent writer: a reader never sees 'nothing yet' or a torn value."""

import multiprocessing as mp

from app.ipc.channel import LatestValue


def _write_many(name: str, count: int, started) -> None:
    channel = LatestValue(name, create=False)
    channel.write((0, b"x" * 64))
    started.set()
    for i in range(1, count + 1):
        channel.write((i, b"x" * (64 + i % 300)))
    channel.close()


def test_reader_never_sees_an_empty_or_torn_value_while_the_writer_runs():
    channel = LatestValue(size=4096)
    ctx = mp.get_context("spawn")
    started = ctx.Event()
    count = 200_000
    writer = ctx.Process(target=_write_many, args=(channel.name, count, started))
    writer.start()
    try:
        assert started.wait(30), "the writer process did not start"
        last, reads, alive = -1, 0, True
        while alive:
            alive = writer.is_alive()
            value = channel.read()
            assert value is not None, f"read 'nothing written yet' after value {last}"
            i, payload = value
            assert i >= last, f"went back from {last} to {i}"
            assert payload == b"x" * (64 + i % 300), f"torn payload for value {i}"
            last, reads = i, reads + 1
        assert writer.exitcode == 0
        assert last == count
        assert reads > 1000
    finally:
        writer.join(10)
        channel.close()
