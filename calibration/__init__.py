"""Propeller and ESC characterisation from test-stand CSV files (thesis sec. 5.4)."""
