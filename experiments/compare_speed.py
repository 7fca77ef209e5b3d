"""`python -m experiments.compare_speed` = `cdmjax compare_speed` (cdmjax/commands/compare_speed.py)."""
import sys
from cdmjax.commands import compare_speed as _command
sys.exit(_command.main()) if __name__ == "__main__" else sys.modules.__setitem__(__name__, _command)
