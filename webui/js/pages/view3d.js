// The viser 3D view, embedded; "show in 3D" buttons elsewhere drive it through /api/view/show.
// The view opens as the signed-in user: a ticket from the API (their name and role, signed by the
// view, good for a minute) goes in the websocket's address, and its teaching controls follow the role.
import { api, auth, html } from "../api.js";

export async function render(root) {
  const health = await api("/api/health");
  if (!health.viser_port) {
    root.innerHTML = `<section class="wide"><p class="empty">The 3D view is off on this server (TEACHBENCH_VIEW=false).</p></section>`;
    return;
  }
  const page = `${location.protocol}//${location.hostname}:${health.viser_port}/`;
  const url = (await auth()).logins ? `${page}?websocket=${encodeURIComponent(await socketWithTicket(page))}` : page;
  root.innerHTML = html`<section class="wide viewer"><iframe id="viewer" title="3D view" src="${url}"></iframe>
    <p class="hint">Replay, teaching (drag the hand gizmo, record at 50 Hz, capture targets), the closed-loop grasp, the SVM's decision regions and the bench map with its "teach here next" flags (and a button that puts the cube there) are in the panel on the right. Practice in the panel's Teach folder rehearses without storing anything. <a href="${url}" target="_blank">Open in its own tab</a>.</p></section>`;
}

async function socketWithTicket(page) {
  const { ticket } = await api("/api/view/ticket");
  return `${page.replace(/^http/, "ws")}?ticket=${encodeURIComponent(ticket)}`;
}
