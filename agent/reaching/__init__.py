"""Reaching with Sigma-Pi neurons (thesis Ch. 4): unified, cubic and unsupervised-then-RL learners."""
