"""`python -m experiments.fingerprint` = `cdmjax fingerprint` (cdmjax/commands/fingerprint.py)."""
import sys
from cdmjax.commands import fingerprint as _command
sys.exit(_command.main()) if __name__ == "__main__" else sys.modules.__setitem__(__name__, _command)
