# Grafana dashboard provider: loads every dashboard JSON of deploy/grafana/dashboards/.
# Copy to /etc/grafana/provisioning/dashboards/ and the dashboards to the path below.
apiVersion: 1
providers:
  - name: latticetwin
    orgId: 1
    folder: LatticeTwin
    type: file
    disableDeletion: true
    allowUiUpdates: false
    updateIntervalSeconds: 60
    options:
      path: /var/lib/grafana/dashboards/latticetwin
      foldersFromFilesStructure: false
