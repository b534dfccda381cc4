# A multirun of jaxcur-fig5 or jaxcur-sweep runs every job even when some fail; then it ends
# with the study's summary (jaxcur-aggregate over the sweep directory: DIR/aggregate/), and
# lists the failed jobs and exits 1 if any failed. Hydra ends callbacks in reverse order, so
# the summary comes first. Without the summary: hydra/callbacks=failed_jobs
failed_jobs:
  _target_: jaxcur.apps.launch.FailedJobs
study_summary:
  _target_: jaxcur.apps.launch.StudySummary
