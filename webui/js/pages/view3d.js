// The viser 3D view, embedded; "show in 3D" buttons elsewhere drive it through /api/view/show.
import { api, html } from "../api.js";

export async function render(root) {
  const health = await api("/api/health");
  if (!health.viser_port) {
    root.innerHTML = `<section class="wide"><p class="empty">The 3D view is off on this server (TEACHBENCH_VIEW=false).</p></section>`;
    return;
  }
  const url = `${location.protocol}//${location.hostname}:${health.viser_port}/`;
  root.innerHTML = html`<section class="wide viewer"><iframe id="viewer" title="3D view" src="${url}"></iframe>
    <p class="hint">Replay, teaching (drag the hand gizmo, record at 50 Hz, capture targets), the closed-loop grasp, the SVM's decision regions and the bench map with its "teach here next" flags (and a button that puts the cube there) are in the panel on the right. <a href="${url}" target="_blank">Open in its own tab</a>.</p></section>`;
}
