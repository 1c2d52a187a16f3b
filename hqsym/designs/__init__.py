"""What defines one generated controller (a design), its configuration files, and the vehicles it
flies.
"""
