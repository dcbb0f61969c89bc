# GENERATED FILE - DO NOT EDIT.
# Made by `python -m derive` (make derive) from derive/codegen.py.
# Inputs (the .py files of derive/) sha256: ef15a85e7ba312d621e970c588f201c78c7cda5c14943f4b592ce31805e99473
"""Generated model artifacts (read by crane_ctrl.model)."""
