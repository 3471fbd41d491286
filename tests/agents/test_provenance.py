"""Every results.json records the CPU (model, flags) and the library versions it was computed with: the fields equal
what /proc/cpuinfo and the libraries themselves report (that the reports hold them: test_agents_bench.py and
test_agents_benchmark.py)."""

from __future__ import annotations

import hashlib
import importlib
import platform
from importlib import metadata
from pathlib import Path

import pytest

from agents.provenance import LIBRARIES, cpu_info, versions

CPUINFO = Path("/proc/cpuinfo")


def _library_versions() -> dict[str, str]:
    """The versions as each installed library reports them (``__version__``; pybullet has none: its distribution)."""
    out = {}
    for module in LIBRARIES:
        try:
            mod = importlib.import_module(module)
        except ImportError:
            continue
        out[module] = getattr(mod, "__version__", None) or metadata.version(LIBRARIES[module])
    return out


def test_versions_are_the_libraries_own():
    import vsenvs

    got = versions()
    assert got["python"] == platform.python_version() and got["vsenvs"] == vsenvs.__version__
    want = _library_versions()
    assert {"numpy", "numba", "gymnasium", "stable_baselines3", "torch", "pybullet"} <= set(want)
    assert {k: v for k, v in got.items() if k not in ("python", "vsenvs")} == want


@pytest.mark.skipif(not CPUINFO.is_file(), reason="Linux: /proc/cpuinfo")
def test_cpu_is_the_first_processor_of_proc_cpuinfo():
    first = CPUINFO.read_text().split("\n\n")[0].splitlines()
    fields = {k.strip(): v.strip() for k, _, v in (line.partition(":") for line in first)}
    cpu = cpu_info()
    flags = fields.get("flags", fields.get("Features", "")).split()
    assert cpu["flags"] == sorted(set(flags)) and len(cpu["flags"]) > 0
    assert cpu["flags_sha256"] == hashlib.sha256(" ".join(sorted(set(flags))).encode()).hexdigest()[:16]
    if "model name" in fields:
        assert cpu["model"] == fields["model name"]
    assert cpu["machine"] == platform.machine() and cpu["source"] == str(CPUINFO)


def test_cpu_of_an_arm_cpuinfo_and_without_one(tmp_path):
    """An ARM kernel's layout (Features per processor, Hardware after the last one); no file: platform.processor()
    and no flags."""
    path = tmp_path / "cpuinfo"
    path.write_text("processor\t: 0\nBogoMIPS\t: 108.00\nFeatures\t: fp asimd evtstrm crc32 aes\nCPU part\t: 0xd08\n"
                    "\nprocessor\t: 1\nBogoMIPS\t: 108.00\nFeatures\t: fp asimd evtstrm crc32 aes\n\n"
                    "Hardware\t: BCM2835\nRevision\t: c03111\n")
    cpu = cpu_info(path)
    assert cpu["model"] == "BCM2835" and cpu["flags"] == ["aes", "asimd", "crc32", "evtstrm", "fp"]
    assert cpu["flags_sha256"] == hashlib.sha256(b"aes asimd crc32 evtstrm fp").hexdigest()[:16]
    none = cpu_info(tmp_path / "missing")
    assert none["flags"] == [] and none["source"] == "platform.processor()"
    assert none["model"] == (platform.processor() or platform.machine())
