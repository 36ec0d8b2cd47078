"""python -m gridjax.cli: the command line (:func:`gridjax.cli.main`)."""
import sys

from .commands import main

sys.exit(main())
