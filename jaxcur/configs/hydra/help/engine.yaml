# Help for the apps that take no config group (fig5, sweep, bench, perception_eval): Hydra's
# default template would list configs/robot, which only play.py accepts.
app_name: ${hydra.job.name}
header: |
  ${hydra.help.app_name} is powered by Hydra.
footer: |
  Powered by Hydra (https://hydra.cc)
  Use --hydra-help to view Hydra specific help
template: |
  ${hydra.help.header}
  == Config ==
  Override anything in the config (foo.bar=value). Each key, its type and its default are
  a field of the app's config dataclass (jaxcur.config: Fig5Config, SweepConfig,
  BenchConfig), documented there.

  $CONFIG

  ${hydra.help.footer}
