# @package logger.csv
# Lightning's CSVLogger: <run dir>/csv/metrics.csv and hparams.yaml (config + git commit)
kind: csv
