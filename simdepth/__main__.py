"""``python -m simdepth COMMAND`` (and ``torchrun -m simdepth train-depth``): the ``simdepth``
command."""

import sys

from simdepth.cli import main

sys.exit(main())
