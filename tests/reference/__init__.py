import hashlib
import json
import os
import platform

# XLA's CPU code for the reference cases and every test: LLVM's vector code capped at AVX2 and no
# XNNPACK/YNNPACK fusions (their kernels pick an instruction set at run time). That is not enough for
# the same bits on every x86-64 machine: the reference cases differ at about 1e-6 in their first chunk
# between CPU generations (library kernels that size their blocks by the caches they find), and
# training amplifies that. So a reference records the machine it was made on (`machine()`).
PORTABLE_XLA_FLAGS = ("--xla_cpu_max_isa=AVX2 --xla_cpu_experimental_ynn_fusion_type= "
                      "--xla_cpu_experimental_xnn_fusion_type=")


def _cpu_flags() -> list[str]:
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith(("flags", "Features")):
                    return sorted(set(line.split(":", 1)[1].split()))
    except OSError:
        pass
    return []


def _cache_sizes() -> list[str]:
    root = "/sys/devices/system/cpu/cpu0/cache"
    out = []
    for name in sorted(os.listdir(root)) if os.path.isdir(root) else []:
        try:
            with open(os.path.join(root, name, "level")) as f, open(os.path.join(root, name, "type")) as g, \
                    open(os.path.join(root, name, "size")) as h:
                out.append(f"L{f.read().strip()}{g.read().strip()[0]}={h.read().strip()}")
        except OSError:
            continue
    return out


def machine() -> dict:
    """What decides the bits of a CPU run besides the code: jaxlib's version, the CPU's features and
    caches. `id` is a short hash of the rest, stored with a reference and compared before a test run."""
    import jaxlib

    facts = {"jaxlib": jaxlib.__version__, "arch": platform.machine(), "caches": _cache_sizes(),
             "cpu_flags": _cpu_flags()}
    digest = hashlib.sha256(json.dumps(facts, sort_keys=True).encode()).hexdigest()[:12]
    return {"id": digest, "jaxlib": facts["jaxlib"], "arch": facts["arch"], "caches": facts["caches"]}
