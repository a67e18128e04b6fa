# @package _global_
# The default scale of every job: fits a 2-core CPU.
