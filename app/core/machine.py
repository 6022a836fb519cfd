"""The machine signature: what decides the bits a computation gives on this machine.

The numerics are deterministic on one machine, but torch's CPU kernels (MKL's products, oneDNN's
convolutions, ATen's vectorised loops) pick their code paths by processor, and two paths sum in
different orders. So a trial's counters are bit-identical on machines of one signature and
statistically the same across signatures (docs/reproducing-table1.md). The signature names what
picks those paths: the CPU's vendor and model family, the instruction set torch dispatches to,
and the versions of torch and of its BLAS and oneDNN builds.

Stored runs, sessions and bundles carry the signature (``machine_signature().slug``), and the
pinned-result tests pick the pins written on theirs (results/pins/).
"""

from __future__ import annotations

import functools
import platform
import re
from dataclasses import asdict, dataclass
from pathlib import Path

CPUINFO = Path("/proc/cpuinfo")


@dataclass(frozen=True)
class MachineSignature:
    vendor: str  # "AuthenticAMD", "GenuineIntel", or the machine type where /proc/cpuinfo is silent
    family: str  # the CPU's family and model numbers, e.g. "25-1"
    capability: str  # torch.backends.cpu.get_cpu_capability(): "AVX512", "AVX2", "DEFAULT", ...
    torch: str
    blas: str  # e.g. "mkl-2024.2"
    onednn: str  # e.g. "3.12.0"

    @property
    def slug(self) -> str:
        """One filename-safe word, the same for every machine of this signature."""
        parts = [self.vendor, self.family, self.capability, f"torch{self.torch}", self.blas, f"onednn{self.onednn}"]
        return "_".join(re.sub(r"[^A-Za-z0-9.+-]+", "-", part).strip("-").lower() or "unknown" for part in parts)

    def as_dict(self) -> dict[str, str]:
        return asdict(self) | {"slug": self.slug}


def _cpuinfo_fields() -> dict[str, str]:
    try:
        text = CPUINFO.read_text(errors="replace")
    except OSError:
        return {}
    fields: dict[str, str] = {}
    for line in text.split("\n\n", 1)[0].splitlines():  # the first processor's block
        key, _, value = line.partition(":")
        fields.setdefault(key.strip(), value.strip())
    return fields


def _build_versions(config: str) -> tuple[str, str]:
    """The BLAS and oneDNN versions from torch's build summary (torch.__config__.show())."""
    mkl = re.search(r"Math Kernel Library Version ([0-9.]+)", config)
    blas_info = re.search(r"BLAS_INFO=(\w+)", config)
    blas = f"mkl-{mkl.group(1)}" if mkl else (blas_info.group(1) if blas_info else "none")
    onednn = re.search(r"(?:MKL-DNN|oneDNN) v([0-9.]+)", config)
    return blas, onednn.group(1) if onednn else "none"


@functools.cache
def machine_signature() -> MachineSignature:
    import torch  # the kernels' versions are torch's; importing it is the caller's cost anyway

    fields = _cpuinfo_fields()
    vendor = fields.get("vendor_id") or fields.get("CPU implementer") or platform.machine() or "unknown"
    family = "-".join(fields[key] for key in ("cpu family", "model") if key in fields) or fields.get("CPU part", "")
    blas, onednn = _build_versions(torch.__config__.show())
    return MachineSignature(
        vendor=vendor,
        family=family or "unknown",
        capability=torch.backends.cpu.get_cpu_capability(),
        torch=torch.__version__,
        blas=blas,
        onednn=onednn,
    )
