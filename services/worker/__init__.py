"""The Celery worker that runs the pipeline stages (``services.worker.tasks``).

OpenBLAS is limited to one thread here, before any module loads NumPy: the solvers' dense kernels
are small, and OpenBLAS threads busy-waiting for a core made them several times slower on the
2-core machines (docs/benchmarks.md); each worker process runs one stage at a time.
"""

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
