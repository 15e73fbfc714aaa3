"""The line every benchmark table and results page opens with: CPU model, core count, library
versions."""

from __future__ import annotations

import os
import platform

import hiroc


def cpu_name(cpuinfo: str) -> str | None:
    """The CPU as /proc/cpuinfo's first processor gives it: its model name, with its family and
    model numbers and widest vector units, since a name such as "AMD EPYC" covers generations
    that differ severalfold in training speed. None where the text names no model."""
    fields: dict[str, str] = {}
    for line in cpuinfo.splitlines():
        if not line.strip():
            break  # the first processor's block
        key, _, value = line.partition(":")
        fields[key.strip()] = value.strip()
    if "model name" not in fields:
        return None
    flags = set(fields.get("flags", "").split())
    units = ["AVX-512" if "avx512f" in flags else "AVX2" if "avx2" in flags else None]
    units.append("bf16" if flags & {"avx512_bf16", "amx_bf16"} else None)
    detail = (
        [f"family {fields['cpu family']}, model {fields['model']}"]
        if "cpu family" in fields
        else []
    )
    detail += [", ".join(u for u in units if u)] if any(units) else []
    return fields["model name"] + (f" ({'; '.join(detail)})" if detail else "")


def describe(*libraries: str) -> str:
    """e.g. describe(f"torch {torch.__version__}") -> 'AMD EPYC (family 26, model 2; AVX-512,
    bf16), 2 cores, torch ...'."""
    cpu = None
    try:
        with open("/proc/cpuinfo") as f:
            cpu = cpu_name(f.read())
    except OSError:
        pass
    cpu = cpu or platform.processor() or platform.machine()
    return ", ".join([cpu, f"{os.cpu_count()} cores", *libraries, f"hiroc {hiroc.__version__}"])
