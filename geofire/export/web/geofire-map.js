"use strict";
const D = window.GEOFIRE;
const esc = s => String(s === null || s === undefined ? "" : s).replace(/[&<>"']/g,
  c => ({"&": "&amp;", "<": "&lt;", ">": "&gt;", '"': "&quot;", "'": "&#39;"}[c]));
const utc = s => s ? String(s).replace("T", " ").replace(/:\d\d(\.\d+)?Z$/, " UTC") : "";
const map = L.map("map", {preferCanvas: true, attributionControl: true});
map.attributionControl.setPrefix("Leaflet | geofire");
const overlays = {};
const all = L.featureGroup();
if (D.overlay) {
  const o = L.imageOverlay(D.overlay.href, D.overlay.bounds, {opacity: 0.85}).addTo(map);
  overlays[D.overlay.title] = o;
  all.addLayer(L.rectangle(D.overlay.bounds));
}
const lyr = D.layers;
function add(name, title, layer, on) {
  if (!layer) return;
  overlays[title] = layer;
  if (on) layer.addTo(map);
  if (layer.getBounds && layer.getBounds().isValid()) all.addLayer(L.rectangle(layer.getBounds()));
}
if (lyr.road_edges) add("road_edges", "Roads", L.geoJSON(lyr.road_edges, {style: f => ({
  color: f.properties.condition === "poor" ? "#777" : "#444", weight: 1.5, opacity: 0.7})}), true);
// evacuation zones: the recommended order of warning, first told to leave darkest
if (lyr.evacuation_zones) {
  const last = Math.max(...lyr.evacuation_zones.features.map(f => f.properties.order || 1), 1);
  add("evacuation_zones", "Evacuation zones (when to leave)", L.geoJSON(lyr.evacuation_zones, {
    style: f => { const k = ((f.properties.order || 1) - 1) / Math.max(last - 1, 1);
      return {color: "#3c2878", weight: 1, fillColor: "#3c2878", fillOpacity: 0.45 - 0.35 * k}; },
    onEachFeature: (f, l) => { const p = f.properties; l.bindPopup(
      "<b>" + esc(p.name || p.zone_id) + "</b>: #" + esc(p.order) + " to leave, warned <b>" + esc(utc(p.warn_at)) +
      "</b> (" + esc(p.plan) + " plan)<br>" + esc(p.persons) + " people, " + esc(p.vehicles) + " vehicles" +
      (p.caught_persons ? "<br><b style='color:#c80000'>" + esc(p.caught_persons) + " people caught by the fire</b>" : "") +
      (p.clearance_s === null || p.clearance_s === undefined ? "" : "<br>clear after " +
        esc(Math.round(p.clearance_s / 60)) + " min")); }}), true);
}
// fire isochrones: everything the fire reaches by the slider's time
const RAMP = ["#800026", "#bd0026", "#e31a1c", "#fc4e2a", "#fd8d3c", "#feb24c", "#fed976", "#ffffb2"];
let iso = null, isoMax = 0;
if (lyr.fire_isochrones) {
  const mins = lyr.fire_isochrones.features.map(f => f.properties.minutes || 0);
  isoMax = Math.max(...mins, 1);
  iso = L.geoJSON(lyr.fire_isochrones, {
    style: f => ({color: "#7a0010", weight: 0.6, fillOpacity: 0.45,
                  fillColor: RAMP[Math.min(RAMP.length - 1, Math.floor((f.properties.minutes || 0) / isoMax * (RAMP.length - 1)))]}),
    onEachFeature: (f, l) => l.bindPopup("Fire by <b>" + esc(utc(f.properties.valid_at)) + "</b> (" +
                                          esc(f.properties.minutes) + " min after the reference time)")});
  add("fire_isochrones", "Fire isochrones (time slider)", iso, true);
}
function showUntil(t) {
  if (!iso) return;
  iso.eachLayer(l => { const m = l.feature.properties.minutes || 0;
    l.setStyle({opacity: m <= t ? 1 : 0, fillOpacity: m <= t ? 0.45 : 0}); });
  const when = new Date(Date.parse(D.reference_time) + t * 60000).toISOString();
  document.getElementById("when").textContent = utc(when) + " (+" + Math.round(t) + " min)";
}
if (lyr.routes) add("routes", "Escape routes", L.geoJSON(lyr.routes, {
  style: f => ({color: (f.properties.rank || 1) > 1 ? "#6ea0ff" : "#003cdc", weight: (f.properties.rank || 1) > 1 ? 3 : 5,
                dashArray: (f.properties.rank || 1) > 1 ? "6 5" : null}),
  onEachFeature: (f, l) => { const p = f.properties; l.bindPopup(
    "<b>" + esc(p.start_id) + " &rarr; " + esc(p.shelter_id) + "</b> (" + esc(p.mode) + ", option " + esc(p.rank) + ")<br>" +
    "leave " + esc(utc(p.depart)) + "<br>arrive <b>" + esc(utc(p.eta)) + "</b> (" +
    esc(Math.round((p.travel_time_s || 0) / 60)) + " min, " + esc(Math.round(p.length_m || 0)) + " m)<br>" +
    (p.min_slack_s === null || p.min_slack_s === undefined ? "the fire never reaches this route"
      : "slack before the fire: <b>" + esc(Math.round(p.min_slack_s / 60)) + " min</b>")); }}), true);
if (lyr.trigger_points) add("trigger_points", "Trigger points (leave by)", L.geoJSON(lyr.trigger_points, {
  pointToLayer: (f, ll) => L.circleMarker(ll, {radius: 5, color: "#3c1e00", weight: 1, fillColor: "#ff8c00", fillOpacity: 0.9}),
  onEachFeature: (f, l) => l.bindPopup(esc(f.properties.status) + ": leave by <b>" + esc(utc(f.properties.latest_departure)) +
                                       "</b>" + (f.properties.advice ? "<br>" + esc(f.properties.advice) : ""))}), false);
if (lyr.shelters) add("shelters", "Shelters", L.geoJSON(lyr.shelters, {
  pointToLayer: (f, ll) => L.circleMarker(ll, {radius: 8, color: "#282828", weight: 1.5, fillColor: "#ffd700", fillOpacity: 1}),
  onEachFeature: (f, l) => l.bindPopup("<b>" + esc(f.properties.name || f.properties.shelter_id) + "</b>" +
    (f.properties.best_for ? "<br>best for: " + esc(f.properties.best_for) : "") +
    (f.properties.blocked ? "<br>blocked: " + esc(f.properties.blocked) : ""))}), true);
if (lyr.evacuees) add("evacuees", "People to evacuate (red ring: no safe route)", L.geoJSON(lyr.evacuees, {
  pointToLayer: (f, ll) => { const trapped = f.properties.status && f.properties.status !== "ok";
    return L.circleMarker(ll, {radius: trapped ? 10 : 7, color: trapped ? "#c80000" : "#ffffff", weight: trapped ? 4 : 2,
                              fillColor: "#145aff", fillOpacity: 1}); },
  onEachFeature: (f, l) => { const p = f.properties; const trapped = p.status && p.status !== "ok";
    l.bindPopup("<b>" + esc(p.name || p.start_id) + "</b>" + (trapped ? " <b style='color:#c80000'>NO SAFE ROUTE</b>" : "") +
                (p.advice ? "<br>" + esc(p.advice) : "") + (p.message ? "<br><small>" + esc(p.message) + "</small>" : "")); }}), true);
L.control.layers(null, overlays, {collapsed: false}).addTo(map);
L.control.scale({metric: true, imperial: false}).addTo(map);
const info = L.control({position: "topleft"});
info.onAdd = () => { const d = L.DomUtil.create("div", "panel");
  d.innerHTML = "<h1>" + esc(D.title) + "</h1><div>reference time " + esc(utc(D.reference_time)) + "</div>" +
    (iso ? "<div>fire by <span id='when'></span><br><input id='slider' type='range' min='0' max='" + isoMax +
           "' step='1' value='" + isoMax + "'></div>" : "") +
    (D.synthetic ? "<div class='synthetic'>SYNTHETIC DATA: NOT A REAL FIRE</div>" : "");
  L.DomEvent.disableClickPropagation(d); return d; };
info.addTo(map);
if (iso) { const s = document.getElementById("slider"); s.addEventListener("input", () => showUntil(+s.value)); showUntil(isoMax); }
if (all.getLayers().length) map.fitBounds(all.getBounds(), {padding: [20, 20]}); else map.setView([0, 0], 2);
window.GEOFIRE_READY = true;
