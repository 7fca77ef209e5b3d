"""`python -m experiments.evolve` = `cdmjax evolve` (cdmjax/commands/evolve.py)."""
import sys
from cdmjax.commands import evolve as _command
sys.exit(_command.main()) if __name__ == "__main__" else sys.modules.__setitem__(__name__, _command)
