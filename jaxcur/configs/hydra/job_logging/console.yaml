# Hydra's default job logging without its file handler: a run directory holds only what the
# run recorded in its manifest (docs/usage.md, "The results store"), so nothing is written before the
# run is accepted.
version: 1
formatters:
  simple:
    format: '[%(asctime)s][%(name)s][%(levelname)s] - %(message)s'
handlers:
  console:
    class: logging.StreamHandler
    formatter: simple
    stream: ext://sys.stdout
root:
  level: INFO
  handlers: [console]

disable_existing_loggers: false
