"""Adaptive campaigns: the `[adaptive]` protocol table and the choice of the next setpoint.

`spec` parses the table; `design` holds the linearised posterior of the calibration's parameters and
the rule that scores candidate setpoints by expected information per lab second. Neither touches a
bench: the runner's `labq.runner.adaptive` feeds them the stored points and the bench's limits.
"""
