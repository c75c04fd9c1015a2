"""``dscquad fly`` (two processes) on a free instance, for the fault tests: its ports and its processes."""

from __future__ import annotations

import contextlib
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

from vehicle_helpers import free_instance, free_udp_port

from mavlink_bridge.gcs import API_LOCAL_PORT, GCS_LOCAL_PORT
from mavlink_bridge.link import SIM_PORT


@dataclass(frozen=True)
class FlyPorts:
    """Where a running ``dscquad fly`` listens, and where it sends its ground-station traffic."""

    launcher: subprocess.Popen[bytes]
    stderr: Path
    autopilot_pid: int
    sitl_pid: int
    sim: int  # the autopilot's simulator port
    sitl: int  # the simulator's own port
    gcs_local: int  # the ground-station link (receives)
    api_local: int  # the API link (receives)
    gcs: int  # where ground-station traffic is sent (a station listens there)
    api: int  # where API traffic is sent

    def every_port(self) -> dict[str, int]:
        return {"simulator port": self.sim, "SITL port": self.sitl, "ground-station link": self.gcs_local,
                "API link": self.api_local}  # fmt: skip

    def alive(self) -> bool:
        return all(Path(f"/proc/{pid}").exists() and _state(pid) != "Z" for pid in (self.autopilot_pid, self.sitl_pid))


def _state(pid: int) -> str:
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return "gone"


def _children(pid: int) -> dict[int, bytes]:
    out = {}
    for d in Path("/proc").iterdir():
        if not d.name.isdigit():
            continue
        try:
            fields = (d / "stat").read_text().rsplit(")", 1)[1].split()
            if int(fields[1]) == pid:
                out[int(d.name)] = (d / "cmdline").read_bytes()
        except OSError:
            continue
    return out


def _child(kids: dict[int, bytes], module: bytes) -> int | None:
    """The pid of the child whose command line runs ``module`` (``b"-m\\0sitl"``), None if none does yet."""
    return next((p for p, c in kids.items() if module in c), None)


@contextlib.contextmanager
def running_fly(tmp_path: Path, *extra: str, timeout_s: float = 60.0) -> Iterator[FlyPorts]:
    """``dscquad fly`` with both children up; stopped (SIGINT, bounded) when the block ends."""
    n, gcs, api = free_instance(), free_udp_port(), free_udp_port()
    err = tmp_path / f"fly-{n}.stderr"
    with open(err, "wb") as fh:
        fly = subprocess.Popen(
            [
                sys.executable,
                "-m",
                "missions.fly",
                "--instance",
                str(n),
                "--gcs-port",
                str(gcs),
                "--api-port",
                str(api - n),
                "--sysid",  # the helpers' stations talk to system 1 (the default is instance + 1, as PX4)
                "1",
                *extra,
            ],  # fmt: skip
            cwd=tmp_path,
            stdout=subprocess.DEVNULL,
            stderr=fh,
        )
    try:
        deadline = time.monotonic() + timeout_s
        # Both children exec'd: until its exec a forked child's command line is still the launcher's.
        while True:
            kids = _children(fly.pid)
            ap, sim = _child(kids, b"-m\0autopilot"), _child(kids, b"-m\0sitl")
            if ap is not None and sim is not None:
                break
            if fly.poll() is not None or time.monotonic() > deadline:
                raise RuntimeError(f"dscquad fly did not start: {err.read_text(errors='replace')}")
            time.sleep(0.05)
        args = kids[sim].split(b"\0")
        sitl_port = int(args[args.index(b"--bind-port") + 1])
        yield FlyPorts(fly, err, ap, sim, SIM_PORT + n, sitl_port, GCS_LOCAL_PORT + n, API_LOCAL_PORT + n, gcs, api)
    finally:
        if fly.poll() is None:
            fly.send_signal(signal.SIGINT)
            try:
                fly.wait(30)
            except subprocess.TimeoutExpired:
                fly.kill()
                fly.wait(10)
