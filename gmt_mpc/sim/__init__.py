"""The multi-rate closed loop: exogenous sequences, the compiled inner loop, and the guidance loop."""
