# An MLflow run (pip install 'rlgrad[mlflow]'): mlflow.tracking_uri, mlflow.experiment.
mlflow: true
