"""Compiled kernels for terrain sampling and ray marching (numba, cached on disk).

Everything here works on the packed terrain of :mod:`horizon_nav.core.dem.terrain` and on
plain floats, so numba compiles it to tight loops. The Python-facing API lives in
:mod:`horizon_nav.core.raytrace` and :mod:`horizon_nav.core.horizon`.

Acceleration: each layer carries a max-height pyramid. A ray (or a sweep along an azimuth)
advances in blocks of 2^k steps; a block is skipped whole when a bound on the terrain under
its footprint proves it cannot touch the ray (or cannot beat the highest elevation so far).

Speed: the marching kernels (sweep_march, sweep_refine, first_hit, ...) allocate nothing and
are compiled with ``_nrt=False``. With reference counting on, every inlined helper that
unpacks the terrain tuple increfs and decrefs its seven arrays (atomic operations the
pruning pass cannot remove across the loops); that was more than half the run time.
"""

from horizon_nav.core.kernels.rays import bisect_kernel, first_hit
from horizon_nav.core.kernels.sweep import sweep_kernel
from horizon_nav.core.kernels.terrain import heights_kernel

__all__ = ["bisect_kernel", "first_hit", "heights_kernel", "sweep_kernel"]
