"""Modules the tests import (not test modules): pytest collects nothing here."""
