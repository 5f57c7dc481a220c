"""jaxsim: a pure-functional JAX simulator of floating-base robots (see README.md).

Importing jaxsim sets ``OPENBLAS_NUM_THREADS=1`` unless it is already set: on the CPU,
XLA calls LAPACK (Cholesky factorisations and triangular solves of 29 x 29 to 64 x 64
matrices) through scipy's OpenBLAS, whose own thread pool then competes with XLA's for
the cores; the reverse pass of the whole-body controller's QP, many small solves, ran
several times slower with the default thread count on a 2-core machine. It takes effect
only if OpenBLAS has not been loaded yet (jaxsim imported before scipy's linear algebra
is used).
"""

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
