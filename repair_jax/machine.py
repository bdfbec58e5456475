"""The machine a result was measured on, named in one line (printed beside every figure)."""

from __future__ import annotations

import os
import platform


def machine_description() -> str:
    """One line naming the machine: CPU model, cores, platform, jax backend and version."""
    import jax

    cpu = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    cpu = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    devices = ", ".join(sorted({d.device_kind for d in jax.devices()}))
    return (
        f"{cpu}; {os.cpu_count()} cores; {platform.system()} {platform.release()}; "
        f"python {platform.python_version()}; jax {jax.__version__} on {jax.default_backend()} "
        f"({devices})"
    )
