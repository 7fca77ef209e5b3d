"""`python -m experiments.front` = `cdmjax front` (cdmjax/commands/front.py)."""
import sys
from cdmjax.commands import front as _command
sys.exit(_command.main()) if __name__ == "__main__" else sys.modules.__setitem__(__name__, _command)
