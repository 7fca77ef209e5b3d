"""`python -m experiments.compare_strategies` = `cdmjax compare_strategies` (cdmjax/commands/compare_strategies.py)."""
import sys
from cdmjax.commands import compare_strategies as _command
sys.exit(_command.main()) if __name__ == "__main__" else sys.modules.__setitem__(__name__, _command)
