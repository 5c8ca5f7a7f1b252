// Typeset every formula that pymdownx.arithmatex (generic mode) wrapped, with KaTeX.
// Inline: <span class="arithmatex">\(...\)</span>; display: <div class="arithmatex">\[...\]</div>.
// A formula KaTeX cannot parse is shown as a .katex-error span (the browser check looks for them).
function nsimTypeset(root) {
  root.querySelectorAll(".arithmatex").forEach(function (el) {
    if (el.dataset.typeset) return;
    var tex = el.textContent.trim();
    var display = el.tagName === "DIV";
    tex = tex.replace(/^\\[(\[]/, "").replace(/\\[)\]]$/, "");
    katex.render(tex, el, {displayMode: display, throwOnError: false});
    el.dataset.typeset = "1";
  });
  document.documentElement.dataset.mathTypeset = "1";
}
if (typeof document$ !== "undefined") {
  document$.subscribe(function () { nsimTypeset(document.body); });
} else {
  document.addEventListener("DOMContentLoaded", function () { nsimTypeset(document.body); });
}
