"""`python -m experiments.soak` = `cdmjax soak` (cdmjax/commands/soak.py)."""
import sys
from cdmjax.commands import soak as _command
sys.exit(_command.main()) if __name__ == "__main__" else sys.modules.__setitem__(__name__, _command)
