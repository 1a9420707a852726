"""Running a job: its tables through `lqtrack-controller`, and reading the logs back."""
