"""The doorbell: the futex page the runtime shares with the sidecar's Python loop."""

from __future__ import annotations

import ctypes
import os

#: Longest single sleep on the doorbell (the parent is checked between sleeps).
SLICE_SECONDS = 0.02

#: Byte offsets in the doorbell page of the runtime's and the sidecar's futex words
#: (``ipc::DOORBELL_OFFSETS``) and CPU hints (``ipc::DOORBELL_CPU_OFFSETS``).
DOORBELL_RUNTIME, DOORBELL_SIDECAR = 0, 64
DOORBELL_RUNTIME_CPU, DOORBELL_SIDECAR_CPU = 128, 192
_SYS_FUTEX = {"x86_64": 202, "aarch64": 98}
_FUTEX_WAIT, _FUTEX_WAKE = 0, 1


class _Timespec(ctypes.Structure):
    _fields_ = [("tv_sec", ctypes.c_long), ("tv_nsec", ctypes.c_long)]


class Doorbell:
    """The runtime's wake-up page (``ec_runtime::ipc::Doorbell``), for the Python loop.

    A waiter sets its word to 1, polls once more and sleeps in ``futex_wait``; the other side clears
    a set word after publishing and wakes it. Python has no fences, so a wake-up can be missed in
    a narrow window: every sleep is bounded (the Rust side sleeps at most 10 ms at a time).
    """

    def __init__(self, fd: int):
        import mmap
        import platform

        number = _SYS_FUTEX.get(platform.machine())
        if number is None:
            raise OSError(f"futex syscall number unknown on {platform.machine()}")
        self._sys_futex = ctypes.c_long(number)
        self._map = mmap.mmap(fd, 4096)
        os.close(fd)
        self._libc = ctypes.CDLL(None, use_errno=True)
        self._syscall = self._libc.syscall
        self._syscall.restype = ctypes.c_long
        self._runtime = ctypes.c_uint32.from_buffer(self._map, DOORBELL_RUNTIME)
        self._sidecar = ctypes.c_uint32.from_buffer(self._map, DOORBELL_SIDECAR)
        self._runtime_cpu = ctypes.c_uint32.from_buffer(self._map, DOORBELL_RUNTIME_CPU)
        self._sidecar_cpu = ctypes.c_uint32.from_buffer(self._map, DOORBELL_SIDECAR_CPU)
        self._getcpu = self._libc.sched_getcpu
        self._runtime_addr = ctypes.addressof(self._runtime)
        self._sidecar_addr = ctypes.addressof(self._sidecar)
        self._timeout = _Timespec(0, int(SLICE_SECONDS * 1e9))

    def ring_runtime(self) -> None:
        """Wakes the runtime if it sleeps (after a state is published)."""
        if self._runtime.value:
            self._runtime.value = 0
            self._syscall(self._sys_futex, ctypes.c_void_p(self._runtime_addr), _FUTEX_WAKE, 1, None, None, 0)

    def worth_spinning(self) -> bool:
        """Notes our CPU; False when the runtime last waited on it (it needs this core to answer)."""
        cpu = self._getcpu() + 1
        self._sidecar_cpu.value = cpu
        return cpu != self._runtime_cpu.value

    def announce(self) -> None:
        """The sidecar is about to sleep: the runtime rings after its next command."""
        self._sidecar.value = 1

    def cancel(self) -> None:
        """Something arrived after ``announce``: no need to be rung."""
        self._sidecar.value = 0

    def sleep(self) -> None:
        """Sleeps until rung or for one slice (call after ``announce`` and one more poll)."""
        self._syscall(self._sys_futex, ctypes.c_void_p(self._sidecar_addr), _FUTEX_WAIT, 1, ctypes.byref(self._timeout), None, 0)
        self._sidecar.value = 0

    def close(self) -> None:
        del self._runtime, self._sidecar, self._runtime_cpu, self._sidecar_cpu
        self._map.close()
