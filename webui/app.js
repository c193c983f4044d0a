// teachbench web UI: the simulated mouth camera and the example target records.
const $ = (id) => document.getElementById(id);

async function api(path, options) {
  const response = await fetch(path, options);
  const body = response.headers.get("content-type")?.includes("json") ? await response.json() : null;
  if (!response.ok) throw new Error(body?.detail ?? `${response.status} ${response.statusText}`);
  return body;
}

function fmt(values) {
  return values.map((v) => v.toFixed(3)).join(", ");
}

async function showCamera() {
  const params = new URLSearchParams({ head_pitch: $("pitch").value, head_yaw: $("yaw").value });
  if ($("placement").value !== "") params.set("placement", $("placement").value);
  $("pitch-out").value = Number($("pitch").value).toFixed(2);
  $("yaw-out").value = Number($("yaw").value).toFixed(2);
  const response = await fetch(`/api/robot/camera.png?${params}`);
  if (!response.ok) {
    $("detection").textContent = (await response.json()).detail;
    $("detection").className = "mono error";
    return;
  }
  const blob = await response.blob();
  $("camera").src = URL.createObjectURL(blob);
  const form = new FormData();
  form.append("image", blob, "render.png");
  try {
    const mark = await api("/api/robot/detect", { method: "POST", body: form });
    $("cross").hidden = false;
    $("cross").style.left = `${mark.cx * 640}px`;
    $("cross").style.top = `${mark.cy * 480}px`;
    $("detection").textContent = `mark at Cx = ${mark.cx.toFixed(4)}, Cy = ${mark.cy.toFixed(4)} (${mark.area_px} px)`;
    $("detection").className = "mono";
  } catch (error) {
    $("cross").hidden = true;
    $("detection").textContent = error.message;
    $("detection").className = "mono error";
  }
}

async function detectPhoto() {
  const file = $("photo").files[0];
  if (!file) return;
  const form = new FormData();
  form.append("image", file);
  try {
    const mark = await api("/api/robot/detect", { method: "POST", body: form });
    $("photo-result").textContent = `${file.name}: Cx = ${mark.cx.toFixed(4)}, Cy = ${mark.cy.toFixed(4)}`;
    $("photo-result").className = "mono";
  } catch (error) {
    $("photo-result").textContent = `${file.name}: ${error.message}`;
    $("photo-result").className = "mono error";
  }
}

async function showExamples() {
  try {
    const data = await api("/api/examples");
    $("examples-summary").textContent =
      `${data.demos.left} left-arm and ${data.demos.right} right-arm demonstrations, ${data.targets.length} targets.`;
    const rows = data.targets.map((t) => {
      const obs = t.observations
        .map((o) => `<img src="/api/examples/images/${o.image.split("/").pop()}" title="${fmt([o.cx, o.cy, o.head_pitch, o.head_yaw])}">`)
        .join("");
      return `<tr><td>${t.index}</td><td>${t.arm}</td><td class="mono">${fmt(t.joints)}</td><td>${obs}</td></tr>`;
    });
    document.querySelector("#targets tbody").innerHTML = rows.join("");
  } catch (error) {
    $("examples-summary").textContent = `${error.message}.`;
  }
}

async function init() {
  const robot = await api("/api/robot");
  const health = await api("/api/health");
  $("health").textContent = health.status === "ok" ? "server ok" : health.status;
  const [pitchLo, yawLo] = robot.head.lower;
  const [pitchHi, yawHi] = robot.head.upper;
  Object.assign($("pitch"), { min: pitchLo, max: pitchHi, value: 0.0 });
  Object.assign($("yaw"), { min: yawLo, max: yawHi, value: 0.45 });
  $("placement").innerHTML =
    `<option value="">no cube</option>` +
    robot.placements.map((p, i) => `<option value="${i}">${i}: x ${p[0].toFixed(3)}, y ${p[1].toFixed(3)}</option>`).join("");
  $("placement").value = "20";
  for (const id of ["pitch", "yaw", "placement"]) $(id).addEventListener("change", showCamera);
  $("photo").addEventListener("change", detectPhoto);
  await Promise.all([showCamera(), showExamples()]);
}

init();
