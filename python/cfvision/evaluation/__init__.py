"""Monte-Carlo landing evaluation: randomised trials flown in lockstep, their statistics, the
table and diagrams of thesis 5.6, and the loop-rate study."""
