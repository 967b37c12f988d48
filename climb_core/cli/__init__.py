"""``climb-cli``: the command line.

- ``main``: compose, eval, report, plugins, doctor;
- ``model_commands``: ``climb-cli model show|diff|export|check``;
- ``scaffold``: ``climb-cli plugin new``, from the templates in ``templates/``.
"""
