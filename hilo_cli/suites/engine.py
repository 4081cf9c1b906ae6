"""Running many items: each in a process of its own (forked from a server that has hilo imported, so a start
costs milliseconds), at most N at once; a process that dies fails its item only, which is run once more and
then reported. Or on a Dask distributed cluster (a Client at an address, or a LocalCluster object), each item
a task retried once. The outcomes come back in the items' order and do not depend on N."""

from __future__ import annotations

import multiprocessing
import time
from typing import Callable

from hilo_cli.suites.runner import Item, Outcome, run_item

PRELOAD = ["hilo_cli.suites.runner", "hilo_cli.loop.problem", "hilo_cli.loop.closed_loop", "hilo_cli.loop.estimators",
           "hilo_cli.estimation.kalman", "hilo_cli.output.results", "hilo_cli.output.folder", "scipy.special",
           "scipy.linalg", "casadi", "numpy"]


def _child(item: Item, conn) -> None:
    conn.send(run_item(item))
    conn.close()


def _context():
    ctx = multiprocessing.get_context("forkserver")
    ctx.set_forkserver_preload(PRELOAD)
    return ctx


def run_local(items: list[Item], jobs: int, on_done: Callable[[Outcome], None] | None = None) -> list[Outcome]:
    ctx = _context()
    pending = list(range(len(items)))
    tries = [0] * len(items)
    running: dict[int, tuple] = {}
    outcomes: dict[int, Outcome] = {}
    while pending or running:
        while pending and len(running) < max(1, jobs):
            i = pending.pop(0)
            recv, send = ctx.Pipe(duplex=False)
            proc = ctx.Process(target=_child, args=(items[i], send), daemon=True, name=f"hilo-suite-{items[i].name}")
            proc.start()
            send.close()
            tries[i] += 1
            running[i] = (proc, recv, time.perf_counter())
        for i, (proc, recv, began) in list(running.items()):
            got = None
            if recv.poll(0.02):
                try:
                    got = recv.recv()
                except EOFError:
                    got = None
                proc.join()
            elif proc.is_alive():
                continue
            else:
                proc.join()
            del running[i]
            if got is None:  # the process died (killed, out of memory, a crash in C)
                if tries[i] < 2:
                    pending.insert(0, i)
                    continue
                got = Outcome(items[i].name, "internal_error", f"its process died twice (exit code {proc.exitcode})",
                              seconds=time.perf_counter() - began)
            got.wall = time.perf_counter() - began
            outcomes[i] = got
            if on_done:
                on_done(got)
    return [outcomes[i] for i in range(len(items))]


def run_dask(items: list[Item], address, on_done: Callable[[Outcome], None] | None = None) -> list[Outcome]:
    """On a Dask cluster: ``address`` is a scheduler address or a cluster object (LocalCluster)."""
    from distributed import Client, as_completed

    from hilo_cli.errors import HiloError, SpecError

    try:
        client = Client(address, timeout="20s")
    except (ValueError, TypeError) as e:
        raise SpecError(f"--dask {address}: {e}", hint="give a scheduler address such as tcp://host:8786") from None
    except OSError as e:
        raise HiloError(f"--dask {address}: no scheduler answered ({e})") from None
    with client:
        futures = [client.submit(run_item, it, key=f"hilo-{k}-{it.name}", retries=1, pure=False)
                   for k, it in enumerate(items)]
        index = {f.key: k for k, f in enumerate(futures)}
        outcomes: dict[int, Outcome] = {}
        for fut in as_completed(futures):
            k = index[fut.key]
            try:
                got = fut.result()
            except Exception as e:  # noqa: BLE001 - a lost worker (KilledWorker) fails its item only
                got = Outcome(items[k].name, "internal_error", f"{type(e).__name__}: {str(e)[:300]}")
            outcomes[k] = got
            if on_done:
                on_done(got)
    return [outcomes[k] for k in range(len(items))]
