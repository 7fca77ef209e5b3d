"""`python -m experiments.snapshots` = `cdmjax snapshots` (cdmjax/commands/snapshots.py)."""
import sys
from cdmjax.commands import snapshots as _command
sys.exit(_command.main()) if __name__ == "__main__" else sys.modules.__setitem__(__name__, _command)
