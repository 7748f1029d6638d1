"""A real Dask cluster for the tests: `dask scheduler` and `dask worker` processes on the
loopback address, as a user starts them by hand; and a gate that holds the cluster's tasks
in flight until the test opens it (a kill or an interrupt that must come mid-task comes
then, whatever the machine's speed, and the tasks themselves can be short)."""

from __future__ import annotations

import contextlib
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

DASK = str(Path(sys.executable).with_name("dask"))
HERE = str(Path(__file__).resolve().parent)
# distributed's own test settings for two of its diagnostics (utils_test.gen_test's config):
# the event loop's latency probe every 0.5 s, not 20 ms, and no sampling profiler in the
# workers. An idle scheduler and two workers used 0.08 of a core with the defaults, 0.02
# with these (20 s idle each, this machine); scheduling, heartbeats and task failure are unchanged
QUIET_DIAGNOSTICS = {"DASK_DISTRIBUTED__ADMIN__TICK__INTERVAL": "500ms",
                     "DASK_DISTRIBUTED__WORKER__PROFILE__ENABLED": "False"}


class Cluster:
    def __init__(self, folder: Path, workers: int):
        self.folder = folder
        folder.mkdir(parents=True, exist_ok=True)
        self.file = folder / "scheduler.json"
        # the workers import this module for the gate (Gate.install runs on them)
        path = os.pathsep.join(filter(None, [HERE, os.environ.get("PYTHONPATH")]))
        env = {**os.environ, "DASK_DISTRIBUTED__WORKER__DAEMON": "False", "PYTHONPATH": path,
               **QUIET_DIAGNOSTICS}
        self.log = open(folder / "cluster.log", "w")  # noqa: SIM115 - closed in stop()
        self.scheduler = subprocess.Popen(
            [DASK, "scheduler", "--host", "127.0.0.1", "--port", "0", "--no-dashboard",
             "--scheduler-file", str(self.file)], stdout=self.log, stderr=self.log, env=env)
        deadline = time.monotonic() + 60
        while not self.file.exists() or not self.file.read_text().strip():
            if time.monotonic() > deadline or self.scheduler.poll() is not None:
                self.stop()
                raise RuntimeError("the dask scheduler did not start")
            time.sleep(0.1)
        self.address = json.loads(self.file.read_text())["address"]
        self.env = env
        # the workers by name; a replacement for a killed one gets a name of its own (the
        # scheduler may not have forgotten the dead one's yet)
        self.workers: dict[str, subprocess.Popen] = {}
        try:
            for k in range(workers):
                self._start_worker(f"w{k}")
            if workers:
                self.wait_for_workers(workers)
        except BaseException:
            self.stop()
            raise

    def _start_worker(self, name: str) -> None:
        # --no-nanny: a killed worker stays dead, as a lost node would
        self.workers[name] = subprocess.Popen(
            [DASK, "worker", self.address, "--nthreads", "1", "--no-nanny", "--no-dashboard",
             "--name", name, "--host", "127.0.0.1"], stdout=self.log, stderr=self.log,
            env=self.env)

    def mend(self) -> None:
        """Every killed worker replaced by a new one, the cluster as many workers again."""
        dead = [name for name, proc in self.workers.items() if proc.poll() is not None]
        for name in dead:
            del self.workers[name]
            self._start_worker(f"{name}+")
        if dead:
            self.wait_for_workers(len(self.workers))

    def client(self):
        from distributed import Client

        return Client(self.address, timeout="20s", set_as_default=False)

    def wait_for_workers(self, n: int) -> None:
        """Until exactly the n workers running are the scheduler's (none it lost left)."""
        with self.client() as c:
            c.wait_for_workers(n, timeout=120)
            deadline = time.monotonic() + 60
            while len(c.scheduler_info(n_workers=-1)["workers"]) != n:
                assert time.monotonic() < deadline, "the scheduler kept a dead worker"
                time.sleep(0.1)

    def kill_worker(self, name: str) -> None:
        self.workers[name].send_signal(signal.SIGKILL)
        self.workers[name].wait(timeout=30)

    @contextlib.contextmanager
    def gate(self, folder: Path, let_through: int = 0):
        """A Gate on every worker of the cluster for the block (removed after it, open)."""
        gate = Gate(folder, let_through)
        with self.client() as client:
            client.run(Gate.install, str(folder), let_through)
        try:
            yield gate
        finally:
            gate.open()
            if self.scheduler.poll() is None:  # (a test may have killed it)
                with self.client() as client:
                    client.run(Gate.remove)

    def stop(self) -> None:
        procs = [*getattr(self, "workers", {}).values(), self.scheduler]
        for proc in procs:
            if proc.poll() is None:
                proc.terminate()
        for proc in procs:
            try:
                proc.wait(timeout=30)
            except subprocess.TimeoutExpired:
                proc.kill()
        self.log.close()


class Gate:
    """Holds granflow's tasks on the workers at their first progress report (after their
    first round of work, so each is in flight on its worker), all but the first
    `let_through` to arrive, until open() is called. Files in `folder` tell the test what
    happened: held-N-WORKER for the N-th task to arrive, held on WORKER; cancelled-N once
    task N, let go, has seen the run's stop flag (granflow.executor's Cancelled)."""

    def __init__(self, folder: Path, let_through: int):
        self.folder, self.let_through = folder, let_through
        folder.mkdir(parents=True, exist_ok=True)

    def held(self) -> list[tuple[int, str]]:
        """(arrival number, worker name) of every task held so far."""
        return sorted((int(p.name.split("-")[1]), p.name.split("-", 2)[2])
                      for p in self.folder.glob("held-*"))

    def cancelled(self) -> set[int]:
        return {int(p.name.split("-")[1]) for p in self.folder.glob("cancelled-*")}

    def wait_held(self, n: int, proc=None, timeout: float = 120) -> list[tuple[int, str]]:
        """Wait until n tasks are held (a child process `proc` that ends first fails)."""
        deadline = time.monotonic() + timeout
        while len(self.held()) < n:
            assert proc is None or proc.poll() is None, proc.stderr.read()
            assert time.monotonic() < deadline, f"{len(self.held())} of {n} tasks held"
            time.sleep(0.05)
        return self.held()

    def open(self) -> None:
        (self.folder / "open").touch()

    # ---- run on the workers (client.run), in the worker process

    @staticmethod
    def install(folder: str, let_through: int, dask_worker=None) -> None:
        from granflow import executor

        root, name = Path(folder), dask_worker.name  # client.run passes its worker
        plain = executor._ClusterStop.is_set

        def is_set(stop) -> bool:
            number = getattr(stop, "gate_number", None)
            if number is None:  # the task's first report: take a number, maybe wait
                number = stop.gate_number = _take_number(root)
                if number >= let_through:
                    (root / f"held-{number}-{name}").touch()
                    while not (root / "open").exists():
                        time.sleep(0.05)
            stopped = plain(stop)
            if stopped:
                (root / f"cancelled-{number}").touch()
            return stopped

        is_set.plain = plain
        executor._ClusterStop.is_set = is_set

    @staticmethod
    def remove() -> None:
        from granflow import executor

        executor._ClusterStop.is_set = getattr(executor._ClusterStop.is_set, "plain",
                                               executor._ClusterStop.is_set)


def _take_number(root: Path) -> int:
    """The next arrival number: the first N whose file this process creates (atomic across
    the workers)."""
    number = 0
    while True:
        try:
            os.close(os.open(root / f"number-{number}", os.O_CREAT | os.O_EXCL))
            return number
        except FileExistsError:
            number += 1
