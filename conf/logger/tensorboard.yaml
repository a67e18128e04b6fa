# @package logger.tensorboard
kind: tensorboard
