# GENERATED FILE - DO NOT EDIT.
# Made by `python -m derive` (make derive) from derive/codegen.py.
# Inputs (derive/*.py) sha256: f59337acb35ed0c431f3e1db1c1f15fce520fc228bf13a9b2e501ee7202dab21
"""Generated model artifacts (read by crane_ctrl.model)."""
