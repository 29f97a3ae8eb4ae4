"""The ROS 2 shell: nodes that translate messages and parameters into calls of the core.

Importing this package sets OPENBLAS_NUM_THREADS=1 (unless the user set it)
before numpy loads: multithreaded BLAS causes rare multi-millisecond stalls
in the small matrix calls of a node.
"""

import os

os.environ.setdefault('OPENBLAS_NUM_THREADS', '1')
