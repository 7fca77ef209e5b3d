"""`python -m experiments.sweep` = `cdmjax sweep` (cdmjax/commands/sweep.py)."""
import sys
from cdmjax.commands import sweep as _command
sys.exit(_command.main()) if __name__ == "__main__" else sys.modules.__setitem__(__name__, _command)
