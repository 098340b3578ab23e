"""Running an estimator and scoring it: evaluate (the core step), scoring (the error definitions),
guards (the checks on an estimate), consistency (NEES and NIS), plugins and params (estimators
and their parameters from names and text), broad (BROAD's scoring of its trials)."""
