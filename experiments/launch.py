"""`python -m experiments.launch` = `cdmjax launch` (cdmjax/commands/launch.py)."""
import sys
from cdmjax.commands import launch as _command
sys.exit(_command.main()) if __name__ == "__main__" else sys.modules.__setitem__(__name__, _command)
