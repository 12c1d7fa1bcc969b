// The patient form, shared by "new patient" and "edit profile": fields, checks in the
// browser, and the API's own messages shown beside the form.
import { el, say } from "./common.js";

export const FIELDS = [
  { name: "code", label: "Patient code", type: "text", required: true, hint: "Pseudonymous code, no names." },
  { name: "affected_side", label: "Affected side", type: "select", options: ["left", "right"], required: true },
  { name: "upper_arm_length_m", label: "Upper arm length (m)", type: "number", min: 0.15, max: 0.45, step: 0.005, required: true },
  { name: "shoulder_offset_m", label: "Shoulder offset v (m)", type: "number", min: 0.0, max: 0.3, step: 0.005, required: true },
  { name: "arm_weight_n", label: "Arm weight (N)", type: "number", min: 0, max: 120, step: 0.5, required: true },
  { name: "notes", label: "Notes", type: "textarea" },
];

/** Fill `form` with the fields (and a submit button); returns helpers. */
export function buildPatientForm(form, { submitLabel, values = {}, idPrefix = "p" }) {
  const grid = el("div", { class: "form-grid" });
  for (const f of FIELDS) {
    const id = `${idPrefix}-${f.name}`;
    let input;
    if (f.type === "select") {
      input = el("select", { id, name: f.name, required: f.required });
      for (const o of f.options) input.append(el("option", { value: o }, o));
    } else if (f.type === "textarea") {
      input = el("textarea", { id, name: f.name, rows: 2 });
    } else {
      input = el("input", { id, name: f.name, type: f.type, min: f.min, max: f.max, step: f.step, required: f.required, inputmode: f.type === "number" ? "decimal" : undefined });
    }
    if (values[f.name] !== undefined && values[f.name] !== null) input.value = values[f.name];
    const err = el("p", { class: "field-error", id: `${id}-err`, hidden: true });
    input.setAttribute("aria-describedby", `${id}-err`);
    const box = el("div", { class: f.type === "textarea" ? "wide" : "" }, el("label", { for: id }, f.label), input, err);
    if (f.hint) box.append(el("p", { class: "hint" }, f.hint));
    grid.append(box);
  }
  const msg = el("div", { role: "alert", hidden: true, id: `${idPrefix}-msg` });
  form.replaceChildren(grid, msg, el("p", {}, el("button", { type: "submit" }, submitLabel)));

  function fieldError(name, text) {
    const input = form.elements[name];
    const err = document.getElementById(`${idPrefix}-${name}-err`);
    input.setAttribute("aria-invalid", text ? "true" : "false");
    err.textContent = text || "";
    err.hidden = !text;
  }

  /** Check the fields; returns the body or null (with messages shown). */
  function read() {
    const body = {};
    let first = null;
    for (const f of FIELDS) {
      const input = form.elements[f.name];
      let problem = "";
      let v = input.value.trim();
      if (f.type === "number") {
        const n = Number(v);
        if (v === "" && f.required) problem = "Required.";
        else if (!Number.isFinite(n)) problem = "Enter a number.";
        else if (f.min !== undefined && n < f.min) problem = `At least ${f.min}.`;
        else if (f.max !== undefined && n > f.max) problem = `At most ${f.max}.`;
        v = n;
      } else if (f.required && !v) {
        problem = "Required.";
      }
      fieldError(f.name, problem);
      if (problem && !first) first = input;
      body[f.name] = v;
    }
    if (first) {
      say(msg, "Please correct the marked fields.", "error");
      first.focus();
      return null;
    }
    say(msg, "");
    return body;
  }

  return { read, msg, fieldError };
}
