"""Adapters to other simulators' controller contracts."""
