# @package _global_
logger: {}
