"""Helpers shared by the test files (fakes, tiny dataset layouts, parity weights); no tests here."""
