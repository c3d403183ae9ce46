# Grafana data source for a LatticeTwin site: the Prometheus that reads the scrape file
# `latticetwin prometheus --site FILE --out prometheus.yml` wrote. Copy this file to
# /etc/grafana/provisioning/datasources/ and point url at that Prometheus.
apiVersion: 1
datasources:
  - name: LatticeTwin Prometheus
    uid: lt-prom
    type: prometheus
    access: proxy
    url: http://127.0.0.1:9090
    isDefault: true
    editable: false
    jsonData:
      timeInterval: 15s
