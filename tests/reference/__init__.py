
# XLA's CPU code for the reference cases and every test: LLVM's vector code capped at AVX2 and no
# XNNPACK/YNNPACK fusions (their kernels pick an instruction set at run time), so a run gives the same
# bits on any x86-64 machine with AVX2, as the bit-identity tests need. They cost these tests no time.
PORTABLE_XLA_FLAGS = ("--xla_cpu_max_isa=AVX2 --xla_cpu_experimental_ynn_fusion_type= "
                      "--xla_cpu_experimental_xnn_fusion_type=")
