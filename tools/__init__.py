"""Offline tools over mission logs: replay, metrics, path-loss fitting, figures."""
