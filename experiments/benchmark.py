"""`python -m experiments.benchmark` = `cdmjax benchmark` (cdmjax/commands/benchmark.py)."""
import sys
from cdmjax.commands import benchmark as _command
sys.exit(_command.main()) if __name__ == "__main__" else sys.modules.__setitem__(__name__, _command)
