"""`python -m experiments.analyze` = `cdmjax analyze` (cdmjax/commands/analyze.py)."""
import sys
from cdmjax.commands import analyze as _command
sys.exit(_command.main()) if __name__ == "__main__" else sys.modules.__setitem__(__name__, _command)
