"""The MLflow record: writing and reading it (tracking), export and import (transfer), the UI's saved view,
the recorded times (timing). The reports read the record through this room."""
