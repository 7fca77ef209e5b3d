"""`python -m experiments.compare_logs` = `cdmjax compare_logs` (cdmjax/commands/compare_logs.py)."""
import sys
from cdmjax.commands import compare_logs as _command
sys.exit(_command.main()) if __name__ == "__main__" else sys.modules.__setitem__(__name__, _command)
