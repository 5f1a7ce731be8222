import os

# Keep BLAS single-threaded in tests: the machine has 2 cores and tests may run in
# parallel with other work; results must not depend on threading.
os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("MKL_NUM_THREADS", "1")
