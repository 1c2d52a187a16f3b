"""Flying the controller: simulations, the paper's experiment, studies, scenarios, tuning, the
firmware's controllers as peers, and where the firmware is and how it is compiled
(``firmware_tree``).
"""
