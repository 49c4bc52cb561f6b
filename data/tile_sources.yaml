# Imagery services `orthonav maps fetch --source NAME` knows. Check each service's terms of use
# before fetching: most allow caching for offline use only under a paid plan.
#   url:          template; {z} {x} {y} (XYZ), {q} (Bing quadkey), {s} (subdomain), {key}, {session}
#   headers:      extra request headers; values may use {key} / {session}
#   session:      a session token made before the first tile (POST url with body; token_field of the JSON reply)
#   requests_per_s / max_connections: what we allow ourselves per host
#   capture_date_header: response header with the imagery capture date (ISO), where the service sends one
esri-world-imagery:
  url: https://server.arcgisonline.com/ArcGIS/rest/services/World_Imagery/MapServer/tile/{z}/{y}/{x}
  attribution: "Source: Esri, Maxar, Earthstar Geographics, and the GIS User Community"
  max_zoom: 19
  requests_per_s: 8
  max_connections: 4

google-satellite:
  url: https://tile.googleapis.com/v1/2dtiles/{z}/{x}/{y}?session={session}&key={key}
  needs_key: true
  session:
    url: https://tile.googleapis.com/v1/createSession?key={key}
    method: POST
    body: '{"mapType": "satellite", "language": "en-US", "region": "US"}'
    content_type: application/json
    token_field: session
  attribution: "Imagery (c) Google"
  max_zoom: 20
  requests_per_s: 20
  max_connections: 6

bing-aerial:
  url: https://ecn.t{s}.tiles.virtualearth.net/tiles/a{q}.jpeg?g=1
  subdomains: ["0", "1", "2", "3"]
  attribution: "(c) Microsoft Corporation"
  max_zoom: 19
  requests_per_s: 8
  max_connections: 4

mapbox-satellite:
  url: https://api.mapbox.com/v4/mapbox.satellite/{z}/{x}/{y}.jpg90?access_token={key}
  needs_key: true
  attribution: "(c) Mapbox (c) Maxar"
  max_zoom: 19
  requests_per_s: 10
  max_connections: 6

maptiler-satellite:
  url: https://api.maptiler.com/tiles/satellite-v2/{z}/{x}/{y}.jpg?key={key}
  needs_key: true
  attribution: "(c) MapTiler (c) OpenStreetMap contributors"
  max_zoom: 19
  requests_per_s: 10
  max_connections: 4
