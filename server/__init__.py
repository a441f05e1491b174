"""Duet's server: the simulated cell, the controller, sessions, the CLI and the HTTP API.

The compiled kernels' disk cache is kept per version of this package's sources (see
`kernel_cache`): set before any module defines a kernel.
"""

from server.kernel_cache import use_kernel_cache

use_kernel_cache()
