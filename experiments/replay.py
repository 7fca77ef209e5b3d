"""`python -m experiments.replay` = `cdmjax replay` (cdmjax/commands/replay.py)."""
import sys
from cdmjax.commands import replay as _command
sys.exit(_command.main()) if __name__ == "__main__" else sys.modules.__setitem__(__name__, _command)
