# GENERATED FILE - DO NOT EDIT.
# Made by `python -m derive` (make derive) from derive/codegen.py.
"""Generated model artifacts (read by crane_ctrl.model)."""
