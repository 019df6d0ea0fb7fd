"""Pure builders of the three subproblems: plain arrays in, problem values out, no solver."""
