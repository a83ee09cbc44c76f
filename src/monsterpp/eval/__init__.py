"""Evaluation: benchmark metrics (``metrics``), the harness (``evaluate``), submission writers."""
