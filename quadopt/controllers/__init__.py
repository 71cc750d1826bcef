"""Built-in controllers, plugins of the entry-point group ``quadopt.controllers``.

- ``se3`` (:mod:`quadopt.controllers.se3`): the report's geometric controller, the default.
- ``se3-adaptive`` (:mod:`quadopt.controllers.adaptive`): se3 with an online mass estimate.
- ``mpc`` (:mod:`quadopt.controllers.mpc`): linear MPC through CasADi's QP plugins (daqp default).

The contract is :class:`quadopt.control.Controller`; ``quadopt/controllers/README.md`` shows a
minimal controller of a third party. ``quadopt controllers`` lists what is installed.
"""
