"""visplan service: the REST API, the job store and executor, and the `visplan` CLI."""
