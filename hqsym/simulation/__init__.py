"""Flying the controller: simulations, the paper's experiment, studies, scenarios, tuning, the
firmware's controllers as peers.
"""
