# GENERATED FILE - DO NOT EDIT.
# Made by `python -m derive` (make derive) from derive/codegen.py.
# Inputs (the .py files of derive/) sha256: 5d59715164cbf08402e6a1fa0a37aad9bef8b741f8287442cc4d02bbc0ab571b
"""Generated model artifacts (read by crane_ctrl.model)."""
