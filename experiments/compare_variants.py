"""`python -m experiments.compare_variants` = `cdmjax compare_variants` (cdmjax/commands/compare_variants.py)."""
import sys
from cdmjax.commands import compare_variants as _command
sys.exit(_command.main()) if __name__ == "__main__" else sys.modules.__setitem__(__name__, _command)
