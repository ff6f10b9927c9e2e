"""`avp_cli.run.runner` under the name user scripts import (`avp_cli.runner.run_trials`): the same module."""

import sys

from avp_cli.run import runner

sys.modules[__name__] = runner
