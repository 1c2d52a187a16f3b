"""``hqsym verify``: the derivative-correctness certificate of a design."""
