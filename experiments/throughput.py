"""`python -m experiments.throughput` = `cdmjax throughput` (cdmjax/commands/throughput.py)."""
import sys
from cdmjax.commands import throughput as _command
sys.exit(_command.main()) if __name__ == "__main__" else sys.modules.__setitem__(__name__, _command)
