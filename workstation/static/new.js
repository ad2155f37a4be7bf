// The new-case form: each file is uploaded as it is chosen (checked by the server: name, size, the photograph's
// pixel budget), then "Make the case" runs case creation and the page reloads into the workstation.
const $ = (id) => document.getElementById(id);
const say = (text) => { $('status').textContent = text; };

async function post(path, body) {
  const r = await fetch(path, { method: 'POST', headers: { 'X-Digibot': '1' }, body });
  const j = await r.json();
  if (!r.ok) throw new Error(j.error || `HTTP ${r.status}`);
  return j;
}

for (const input of document.querySelectorAll('input[type=file]')) {
  input.addEventListener('change', async () => {
    const f = input.files[0];
    if (!f) return;
    say(`uploading ${f.name}…`);
    try {
      await post(`/api/upload?role=${input.dataset.role}&name=${encodeURIComponent(f.name)}`, f);
      say(`${f.name}: uploaded`);
    } catch (e) { input.value = ''; say(e.message); }
  });
}

$('new-case').addEventListener('submit', async (e) => {
  e.preventDefault();
  say('making the case…');
  try { await post('/api/create', '{}'); location.reload(); } catch (err) { say(err.message); }
});

fetch('/api/state').then((r) => r.json()).then((st) => { $('folder').textContent = st.folder || ''; });
