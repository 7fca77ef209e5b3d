"""`python -m experiments.population` = `cdmjax population` (cdmjax/commands/population.py)."""
import sys
from cdmjax.commands import population as _command
sys.exit(_command.main()) if __name__ == "__main__" else sys.modules.__setitem__(__name__, _command)
