"""`avp_cli.run.trials` under the name user scripts import (`avp_cli.trials.run_trial`): the same module."""

import sys

from avp_cli.run import trials

sys.modules[__name__] = trials
