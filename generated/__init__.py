# GENERATED FILE - DO NOT EDIT.
# Made by `python -m derive` (make derive) from derive/codegen.py.
# Inputs (the .py files of derive/) sha256: a75940a6076c2e3ed3c9c041551658da93016e78e798919623af8fe17aa7d2c3
"""Generated model artifacts (read by crane_ctrl.model)."""
