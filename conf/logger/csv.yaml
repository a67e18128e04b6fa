# @package logger.csv
kind: csv
