"""`python -m experiments.gpu_check` = `cdmjax gpu_check` (cdmjax/commands/gpu_check.py)."""
import sys
from cdmjax.commands import gpu_check as _command
sys.exit(_command.main()) if __name__ == "__main__" else sys.modules.__setitem__(__name__, _command)
