# Environment of every Dask worker process started by a nanny (`dask worker`), as the
# library's local cluster sets it (energy_model.cluster.worker_config): one BLAS/OpenMP
# thread per single-threaded worker, and glibc's heap kept for arrays up to 32 MiB (Dask's
# default MALLOC_TRIM_THRESHOLD_=65536 makes every temporary array a fresh mmap, about
# 15 % more CPU per trip). Use with: DASK_CONFIG=examples/dask dask scheduler / dask worker
distributed:
  nanny:
    pre-spawn-environ:
      MALLOC_TRIM_THRESHOLD_: 67108864
      MALLOC_MMAP_THRESHOLD_: 33554432
      OMP_NUM_THREADS: 1
      OPENBLAS_NUM_THREADS: 1
      MKL_NUM_THREADS: 1
  worker:
    profile:
      enabled: false
  scheduler:
    # keep the copies of a broadcast route network on every worker between batches
    active-memory-manager:
      start: false
