"""``python -m dcmotor_observer <verb>``: see :mod:`dcmotor_observer.cli`."""

import sys

from .cli import main

sys.exit(main())
