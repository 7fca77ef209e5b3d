"""`python -m experiments.fidelity` = `cdmjax fidelity` (cdmjax/commands/fidelity.py)."""
import sys
from cdmjax.commands import fidelity as _command
sys.exit(_command.main()) if __name__ == "__main__" else sys.modules.__setitem__(__name__, _command)
