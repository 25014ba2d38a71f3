"""Errors of pcatmd_msgs_json.

This package sits below pcatmd_control in the dependency order, so it cannot use
``pcatmd_control.errors.PcatmdError``; callers in pcatmd_sim re-raise :class:`SchemaError` as a
PcatmdError (both are ValueErrors), so the ``pcatmd`` dispatcher still prints one line.
"""


class SchemaError(ValueError):
    """A payload does not conform to its schema; the message names the field (``kind.a.b[2]``)."""
