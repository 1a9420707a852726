"""Plant processes written in Python behind the I/O link: the MuJoCo plant (docs/arms.md)."""
