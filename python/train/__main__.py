"""`python -m train`: train a PINN of a pinnpid plant and export it (see train.cli)."""
import sys

from .cli import main

sys.exit(main())
