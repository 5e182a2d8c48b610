# Grafana dashboard provisioning: loads deploy/grafana/isostream.json,
# mounted at /var/lib/grafana/dashboards by the compose file.
apiVersion: 1
providers:
  - name: isostream
    folder: isostream
    type: file
    disableDeletion: true
    options:
      path: /var/lib/grafana/dashboards
