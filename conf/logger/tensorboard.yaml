# @package logger.tensorboard
# TensorBoard event files in <run dir>/tensorboard (`tensorboard --logdir outputs/`); the resolved
# config and git commit are logged as hyperparameters
kind: tensorboard
