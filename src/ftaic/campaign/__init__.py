"""Monte Carlo campaigns: randomized trials, variants, statistics and reports."""
