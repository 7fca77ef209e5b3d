"""`python -m experiments.table_search` = `cdmjax table_search` (cdmjax/commands/table_search.py)."""
import sys
from cdmjax.commands import table_search as _command
sys.exit(_command.main()) if __name__ == "__main__" else sys.modules.__setitem__(__name__, _command)
