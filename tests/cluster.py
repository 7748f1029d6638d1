"""A real Dask cluster for the tests: `dask scheduler` and `dask worker` processes on the
loopback address, as a user starts them by hand."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

DASK = str(Path(sys.executable).with_name("dask"))


class Cluster:
    def __init__(self, folder: Path, workers: int):
        self.folder = folder
        folder.mkdir(parents=True, exist_ok=True)
        self.file = folder / "scheduler.json"
        env = {**os.environ, "DASK_DISTRIBUTED__WORKER__DAEMON": "False"}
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
        # --no-nanny: a killed worker stays dead, as a lost node would
        self.workers = [subprocess.Popen(
            [DASK, "worker", self.address, "--nthreads", "1", "--no-nanny", "--no-dashboard",
             "--name", f"w{k}", "--host", "127.0.0.1"], stdout=self.log, stderr=self.log,
            env=env) for k in range(workers)]
        try:
            if workers:
                self.wait_for_workers(workers)
        except BaseException:
            self.stop()
            raise

    def client(self):
        from distributed import Client

        return Client(self.address, timeout="20s", set_as_default=False)

    def wait_for_workers(self, n: int) -> None:
        with self.client() as c:
            c.wait_for_workers(n, timeout=120)

    def kill_worker(self, k: int) -> None:
        self.workers[k].send_signal(signal.SIGKILL)
        self.workers[k].wait(timeout=30)

    def stop(self) -> None:
        for proc in [*getattr(self, "workers", []), self.scheduler]:
            if proc.poll() is None:
                proc.terminate()
        for proc in [*getattr(self, "workers", []), self.scheduler]:
            try:
                proc.wait(timeout=30)
            except subprocess.TimeoutExpired:
                proc.kill()
        self.log.close()
