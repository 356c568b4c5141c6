"""What keeps a sweep from leaving processes behind or waiting in silence: pool workers that die
with the sweep's process (even when it is SIGKILLed), and a Ray address checked within a bound
before Ray is asked to connect to it (Ray itself retries for minutes without a word)."""

from __future__ import annotations

import ctypes
import os
import signal
import socket
import sys
import threading
import time

from doremi_bt.errors import ConfigError

RAY_CONNECT_TIMEOUT_S = 10.0  # [s] to reach a Ray cluster's address before giving up
RAY_DEFAULT_PORT = 6379
WATCHDOG_PERIOD_S = 0.5  # [s] how often a worker checks that its parent is alive
_PR_SET_PDEATHSIG = 1


def die_with_parent(parent_pid: int) -> None:
    """A pool worker's initializer: end this process when the sweep's process dies, even by
    SIGKILL. On Linux the kernel sends SIGKILL (prctl PR_SET_PDEATHSIG); everywhere a
    watchdog thread exits when the parent process is gone (reparented or not alive)."""
    if sys.platform.startswith("linux"):
        try:
            libc = ctypes.CDLL(None, use_errno=True)
            libc.prctl(_PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0)
        except (OSError, AttributeError):
            pass  # the watchdog below still does it
    direct_parent = os.getppid()

    def parent_alive() -> bool:
        if os.getppid() != direct_parent:
            return False
        try:
            os.kill(parent_pid, 0)
        except ProcessLookupError:
            return False
        except PermissionError:
            return True
        return True

    if not parent_alive():  # the parent died before the signal was armed
        os._exit(1)

    def watch() -> None:
        while parent_alive():
            time.sleep(WATCHDOG_PERIOD_S)
        os._exit(1)

    threading.Thread(target=watch, name="doremi-bt-parent-watchdog", daemon=True).start()


def check_ray_address(address: str, timeout_s: float = RAY_CONNECT_TIMEOUT_S) -> None:
    """Reach ``HOST:PORT`` (or ``ray://HOST:PORT``) over TCP within ``timeout_s``, so a wrong
    address is a clear error instead of Ray's minutes of silent retries. ``auto`` and
    ``local`` are Ray's own lookups and are left to it."""
    text = address.strip()
    if text in ("auto", "local"):
        return
    bare = text.removeprefix("ray://")
    host, sep, port_text = bare.rpartition(":")
    if not sep or "]" in port_text:  # no port: Ray's default GCS port
        host, port_text = bare, str(RAY_DEFAULT_PORT)
    host = host.strip("[]")
    try:
        port = int(port_text)
    except ValueError:
        port = -1
    if not host or not 0 < port < 65536:
        raise ConfigError(
            f"--address {address!r} must look like HOST:PORT or ray://HOST:PORT, e.g. head:6379"
        )
    failures: list[OSError | None] = []

    def attempt() -> None:  # in a thread: the name lookup has no timeout of its own
        try:
            with socket.create_connection((host, port), timeout=timeout_s):
                failures.append(None)
        except OSError as error:
            failures.append(error)

    thread = threading.Thread(target=attempt, name="doremi-bt-ray-address-check", daemon=True)
    thread.start()
    thread.join(timeout_s + 1.0)
    error = failures[0] if failures else TimeoutError()
    if error is not None:
        why = "no answer" if isinstance(error, TimeoutError) else f"{type(error).__name__}: {error}"
        raise ConfigError(
            f"cannot reach the Ray cluster at {address!r} within {timeout_s:g} s ({why}); start it "
            "with 'ray start --head' and pass its address, e.g. --address HEAD:6379"
        ) from None
