# A multirun runs every job even when some fail, then lists the failed ones and exits 1.
failed_jobs:
  _target_: jaxcur.apps.launch.FailedJobs
