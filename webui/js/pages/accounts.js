// Accounts and tokens: an admin's list of the lab's people and their roles; everyone's own API
// tokens (for the CLI, the bridge, scripts); the robot link's allowed addresses (an admin's).
import { $, $$, api, auth, html, raw, toast } from "../api.js";

export async function render(root) {
  const state = await auth();
  const admin = state.user?.role === "admin";
  root.innerHTML = html`<section class="wide"><h2>Accounts</h2>
    ${raw(state.logins ? html`<p>Signed in as <strong>${state.user.name}</strong> (${state.user.role}).</p>` : `<p class="hint">No accounts yet: this server is one person's, and every request is the local user's. The first account you make, an admin, turns logins on: from then on everyone signs in, and every demo, label, job and decision is kept under their name.</p>`)}
    <div id="people"></div>
    <h3>Your API tokens</h3><p class="hint">For the CLI, the bridge and scripts: <code>Authorization: Bearer &lt;token&gt;</code>. A token acts with its own role, never above yours; it is shown once.</p>
    <form id="new-token" class="toolbar"><label>name <input name="name" required maxlength="64" placeholder="bridge on the lab PC"></label>
      <label>role <select name="role">${raw(state.roles.map((r) => `<option${r === state.user?.role ? " selected" : ""}>${r}</option>`).join(""))}</select></label>
      <button class="primary">Make a token</button> <output id="made-token" class="mono"></output></form>
    <table id="tokens"><thead><tr><th>#</th><th>name</th><th>owner</th><th>role</th><th>made</th><th>last used</th><th></th></tr></thead><tbody></tbody></table>
    <div id="addresses"></div></section>`;
  if (admin) await drawPeople(state);
  if (state.logins) {
    $("#new-token").onsubmit = makeToken;
    await drawTokens();
  } else {
    $("#new-token").hidden = true;
    $("#tokens").hidden = true;
  }
  if (admin) await drawAddresses();
}

async function drawPeople(state) {
  const people = state.logins ? await api("/api/accounts") : [];
  $("#people").innerHTML = html`<h3>People</h3><table id="accounts"><thead><tr><th>name</th><th>role</th><th>signs in</th><th>made by</th></tr></thead><tbody>
    ${raw(people.map((a) => html`<tr data-id="${a.id}"><td>${a.name}</td><td><select class="role" aria-label="role of ${a.name}">${raw(state.roles.map((r) => `<option${r === a.role ? " selected" : ""}>${r}</option>`).join(""))}</select></td>
      <td><input type="checkbox" class="enabled" aria-label="${a.name} may sign in"${a.disabled ? "" : " checked"}></td><td>${a.created_by}</td></tr>`).join(""))}</tbody></table>
    <form id="new-account" class="toolbar"><label>name <input name="name" required maxlength="64"></label>
      <label>password <input name="password" type="password" minlength="10" required autocomplete="new-password"></label>
      <label>role <select name="role">${raw(state.roles.map((r) => `<option${r === (people.length ? "teacher" : "admin") ? " selected" : ""}>${r}</option>`).join(""))}</select></label>
      <button class="primary">${people.length ? "Add" : "Make the first account (turns logins on)"}</button> <span class="msg"></span></form>`;
  $$("#accounts tr[data-id]").forEach((row) => {
    const change = (body) => api(`/api/accounts/${row.dataset.id}`, { method: "PATCH", body }).then(() => toast("saved")).catch((error) => toast(error.message, "error"));
    $(".role", row).onchange = (e) => change({ role: e.target.value });
    $(".enabled", row).onchange = (e) => change({ disabled: !e.target.checked });
  });
  $("#new-account").onsubmit = async (e) => {
    e.preventDefault();
    const form = e.target;
    const body = { name: form.name.value, password: form.password.value, role: form.role.value };
    try {
      await api("/api/accounts", { method: "POST", body });
      if (!state.logins) {
        // The first account: logins are on now. Signed in as it, the admin carries on where they were.
        await api("/api/auth/login", { method: "POST", body: { name: body.name, password: body.password } });
        location.reload();
        return;
      }
      toast(`${body.name} can sign in`);
      await render($("#page"));
    } catch (error) {
      $(".msg", form).textContent = error.message;
    }
  };
}

async function drawTokens() {
  const tokens = await api("/api/tokens");
  $("#tokens tbody").innerHTML = tokens.length ? tokens.map((t) => html`<tr data-id="${t.id}"><td>${t.id}</td><td>${t.name}</td><td>${t.owner}</td><td>${t.role}</td>
    <td>${new Date(t.created_at).toLocaleString()}</td><td>${t.last_used_at ? new Date(t.last_used_at).toLocaleString() : "never"}</td>
    <td>${raw(t.revoked_at ? "revoked" : `<button class="revoke">Revoke</button>`)}</td></tr>`).join("") : `<tr><td colspan="7" class="empty">No tokens.</td></tr>`;
  $$("#tokens .revoke").forEach((b) => (b.onclick = async () => {
    await api(`/api/tokens/${b.closest("tr").dataset.id}`, { method: "DELETE" }).catch((error) => toast(error.message, "error"));
    await drawTokens();
  }));
}

async function makeToken(e) {
  e.preventDefault();
  const form = e.target;
  try {
    const made = await api("/api/tokens", { method: "POST", body: { name: form.name.value, role: form.role.value } });
    $("#made-token").textContent = `copy it now, it is not shown again: ${made.token}`;
    await drawTokens();
  } catch (error) {
    toast(error.message, "error");
  }
}

async function drawAddresses() {
  const { entries } = await api("/api/link/addresses");
  $("#addresses").innerHTML = html`<h3>Where the robot link may connect</h3><p class="hint">Hosts, addresses or networks, one a line, with ports after a colon (NAOqi's 9559 and 9503 when none; * any).</p>
    <textarea id="address-list" rows="6" cols="40" aria-label="allowed robot addresses">${entries.join("\n")}</textarea><br><button id="save-addresses">Save</button>`;
  $("#save-addresses").onclick = async () => {
    const list = $("#address-list").value.split("\n").map((l) => l.trim()).filter(Boolean);
    await api("/api/link/addresses", { method: "PUT", body: { entries: list } }).then(() => toast("saved")).catch((error) => toast(error.message, "error"));
  };
}
