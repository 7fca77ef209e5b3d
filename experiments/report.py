"""`python -m experiments.report` = `cdmjax report` (cdmjax/commands/report.py)."""
import sys
from cdmjax.commands import report as _command
sys.exit(_command.main()) if __name__ == "__main__" else sys.modules.__setitem__(__name__, _command)
