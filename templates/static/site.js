// sitegen companion: gallery filters, 3D reveal, channel switch, Neuroglancer base rewrite,
// sortable tables, the site search.
// A classic script (not a module) so it also runs from file://.
(function () {
  "use strict";

  function cards() { return Array.prototype.slice.call(document.querySelectorAll(".card")); }

  function matches(card, wanted) {
    return Object.keys(wanted).every(function (k) {
      // "(none)" picks the crops without a value (no region group); a real value never is.
      if (wanted[k] === "(none)") { return !card.dataset[k]; }
      return !wanted[k] || card.dataset[k] === wanted[k];
    });
  }

  function applyFilters() {
    var selects = document.querySelectorAll("select[data-filter]");
    var wanted = {};
    selects.forEach(function (s) { wanted[s.dataset.filter] = s.value; });
    var all = Array.prototype.slice.call(document.querySelectorAll(".cards .card"));
    var shown = 0;
    all.forEach(function (card) {
      var ok = matches(card, wanted);
      card.hidden = !ok;
      if (ok) { shown += 1; }
    });
    // An option no crop has together with the other filters' choices is greyed out, so that
    // "Kidney" and "Neuropil" cannot be picked together into an empty gallery.
    selects.forEach(function (s) {
      Array.prototype.forEach.call(s.options, function (o) {
        if (!o.value || o.selected) { o.disabled = false; return; }
        var trial = Object.assign({}, wanted);
        trial[s.dataset.filter] = o.value;
        o.disabled = !all.some(function (card) { return matches(card, trial); });
      });
    });
    var out = document.getElementById("filter-count");
    if (out) {
      out.textContent = shown + " of " + all.length + " crops shown" +
        (shown === 0 && all.length ? ": no crop has all of these; set a filter back to all" : "");
    }
  }

  // The gallery's choices live in the page's address too (gallery.html?tissue=Liver&prep=...),
  // so that a reader can send "the Liver crops of Rapid HPF" as a link, and a reload or the
  // browser's way back keeps them. A value the gallery does not offer is ignored.
  function filtersFromAddress() {
    var params = new URLSearchParams(location.search);
    document.querySelectorAll("select[data-filter]").forEach(function (s) {
      var v = params.get(s.dataset.filter);
      if (v !== null && Array.prototype.some.call(s.options, function (o) { return o.value === v; })) {
        s.value = v;
      }
    });
  }

  function filtersToAddress() {
    var params = new URLSearchParams(location.search);
    document.querySelectorAll("select[data-filter]").forEach(function (s) {
      if (s.value) { params.set(s.dataset.filter, s.value); } else { params.delete(s.dataset.filter); }
    });
    var query = params.toString();
    try {
      history.replaceState(history.state, "", location.pathname + (query ? "?" + query : "") +
                           location.hash);
    } catch (e) { /* an address the browser will not rewrite (some file:// setups): kept */ }
  }

  function reveal(card) {
    var viewer = card.querySelector("model-viewer");
    if (!viewer) { return; }
    // Set before model-viewer is defined, the address is read when the element upgrades.
    if (!viewer.getAttribute("src")) { viewer.setAttribute("src", viewer.dataset.src); }
    fetchViewer();
    var button = card.querySelector(".reveal");
    if (button) { button.hidden = true; }
    // The button that had focus is gone: keyboard users continue on the model (arrow keys turn it).
    focusViewer(viewer);
  }

  function focusViewer(viewer) {
    // model-viewer keeps the control that takes the arrow keys inside its shadow root, and the
    // element itself is not focusable: focusing it left the focus on the page body.
    // That control becomes focusable once the model is shown, a few frames after it loads: try
    // on each frame for a second, unless the user has moved on (the focus left the body).
    var tries = 0;
    var go = function () {
      var inner = viewer.shadowRoot && viewer.shadowRoot.querySelector(".userInput[tabindex='0']");
      if (inner) { inner.focus(); }
      var done = document.activeElement === viewer || document.activeElement !== document.body;
      if (!done && tries++ < 60) { window.requestAnimationFrame(go); }
    };
    if (viewer.loaded) { go(); } else { viewer.addEventListener("load", go, { once: true }); }
  }

  function selectChannel(card, button) {
    var name = button.dataset.channel;
    card.querySelectorAll(".channel").forEach(function (b) {
      b.setAttribute("aria-pressed", b === button ? "true" : "false");
    });
    card.querySelectorAll(".colorbar").forEach(function (bar) {
      bar.hidden = bar.dataset.channel !== name;
    });
    var still = card.querySelector("img.poster-only");
    if (still && button.dataset.poster) {
      still.src = button.dataset.poster;
      still.alt = still.alt.replace(/coloured by .*/, "coloured by " + (button.dataset.label || name));
    }
    var viewer = card.querySelector("model-viewer");
    if (viewer && button.dataset.glb) {
      viewer.dataset.src = button.dataset.glb;
      setPoster(viewer, button.dataset.poster);
      viewer.setAttribute("alt", viewer.getAttribute("alt").replace(/coloured by .*/, "coloured by " + (button.dataset.label || name)));
      if (viewer.getAttribute("src")) { viewer.setAttribute("src", button.dataset.glb); }
    }
  }

  function rewriteNeuroglancer() {
    // Links are built with a placeholder site URL when the published URL is unknown; point
    // the mesh source at wherever this page is served from (http(s) only: Neuroglancer cannot
    // read file://).
    if (!/^https?:$/.test(location.protocol)) { return; }
    var root = new URL(document.documentElement.dataset.siteRoot || "./", location.href).href;
    document.querySelectorAll("a.ng-link[data-ng-base]").forEach(function (a) {
      var base = a.dataset.ngBase;
      if (!base || base === root) { return; }
      var href = a.getAttribute("href");
      href = href.split(base).join(root).split(encodeURIComponent(base)).join(encodeURIComponent(root));
      a.setAttribute("href", href);
    });
  }

  function hasWebGL() {
    try {
      var canvas = document.createElement("canvas");
      return !!(canvas.getContext("webgl2") || canvas.getContext("webgl"));
    } catch (e) { return false; }
  }

  function stillImages(why) {
    // Each viewer becomes its poster image (the channel buttons keep switching it), the 3D
    // buttons go, and one line under each says why.
    document.querySelectorAll("model-viewer").forEach(function (viewer) {
      var img = document.createElement("img");
      img.className = "viewer poster-only";
      img.src = viewer.getAttribute("poster") || viewer.dataset.poster;
      img.alt = viewer.getAttribute("alt");
      img.loading = "lazy";
      viewer.replaceWith(img);
      if (why) {
        var note = document.createElement("p");
        note.className = "no-3d";
        note.textContent = why;
        img.insertAdjacentElement("afterend", note);
      }
    });
    // No 3D view will replace the image: the buttons go, and their room with them (a hidden one
    // keeps its room, see site.css).
    document.querySelectorAll(".reveal").forEach(function (b) { b.remove(); });
  }

  function loadViewer() {
    // model-viewer is an ES module; browsers refuse modules (and fetch) from file://, so there
    // the cards keep their poster images and the 3D buttons are hidden; so too without WebGL,
    // where the viewer would stay an empty box.
    var src = document.documentElement.dataset.modelViewer;
    if (!src) { return; }
    if (location.protocol === "file:") {
      // One note for the page, where the 3D view would have been promised.
      if (document.querySelector("model-viewer")) {
        var note = document.createElement("p");
        note.className = "no-3d file-note";
        note.setAttribute("role", "note");
        note.textContent = "Opened from a file, this page shows still images: browsers load the " +
          "3D view only from a web server (run `sitegen serve`, or open the published site).";
        var main = document.querySelector("main") || document.body;
        main.insertBefore(note, main.firstChild);
      }
      stillImages("");
      return;
    }
    if (!hasWebGL()) {
      stillImages("3D needs WebGL, which this browser does not offer: a still image is shown.");
      return;
    }
    // A poster is fetched only when its card comes near the screen (model-viewer would fetch
    // every card's at once: 1.2 MB for the demo gallery before any interaction).
    var viewers = document.querySelectorAll("model-viewer[data-poster]");
    var show = function (viewer) {
      if (!viewer.getAttribute("poster")) { setPoster(viewer, viewer.dataset.poster); }
    };
    if ("IntersectionObserver" in window) {
      var seen = new IntersectionObserver(function (entries) {
        entries.forEach(function (e) {
          if (e.isIntersecting) { show(e.target); seen.unobserve(e.target); }
        });
      }, { rootMargin: "300px" });
      viewers.forEach(function (v) { seen.observe(v); });
    } else {
      viewers.forEach(show);
    }
    // model-viewer itself (1 MB of script) is fetched only when a reader shows an interest in
    // 3D: a pointer over a viewer or its buttons, a touch, the keyboard on Show 3D, or a click.
    // Until then site.css draws each poster itself, so a reader who only looks at the posters
    // never downloads it, and the posters do not wait for it.
    var intent = function (e) {
      if (e.target.closest && e.target.closest(".viewer-box, .channels")) { fetchViewer(); }
    };
    ["pointerover", "touchstart", "focusin"].forEach(function (type) {
      document.addEventListener(type, intent, { passive: true });
    });
  }

  var viewerRequested = false;

  function fetchViewer() {
    // Once per page; the viewers already in it upgrade when the module has run.
    var src = document.documentElement.dataset.modelViewer;
    if (viewerRequested || !src || location.protocol === "file:") { return; }
    viewerRequested = true;
    var script = document.createElement("script");
    script.type = "module";
    script.src = src;
    document.head.appendChild(script);
  }

  function setPoster(viewer, url) {
    // model-viewer draws the poster attribute once it is defined; before, site.css draws the
    // same image from --poster (model-viewer:not(:defined)), at the same place and size.
    // The address is made absolute: a url() passed through a custom property resolves against
    // the style sheet that uses it (static/site.css), not against this page.
    viewer.setAttribute("poster", url);
    var absolute = new URL(url, location.href).href;
    viewer.style.setProperty("--poster", "url(" + JSON.stringify(absolute) + ")");
  }

  function posterNotATabStop() {
    // model-viewer's own poster is a <button> inside its shadow root that does nothing until a
    // model is set: one keyboard stop that acts, Show 3D, not two. A click on the poster shows
    // the model all the same (see the cards' listeners).
    if (!window.customElements) { return; }
    customElements.whenDefined("model-viewer").then(function () {
      document.querySelectorAll("model-viewer").forEach(function (viewer) {
        var root = viewer.shadowRoot;
        var inner = root && root.querySelector("#default-poster");
        if (inner) { inner.tabIndex = -1; }
        // Each viewer's announcements region is a landmark: named by its crop, the gallery's
        // twenty are told apart.
        var live = root && root.querySelector("[role=region][aria-label='Live announcements']");
        var card = viewer.closest(".card");
        if (live && card) { live.setAttribute("aria-label", "Live announcements, " + card.dataset.crop); }
      });
    });
  }

  // A results table of three rows or more sorts by a column when its name is clicked (numbers
  // by value, n/a last either way; text alphabetically), and back the other way on a second
  // click. Ties keep the order the page gave them. Without script the table is as written.
  function sortKey(cell) {
    if (!cell) { return { text: "" }; }
    var text = cell.textContent.trim();
    if (cell.querySelector(".row-context, .badge")) {
      // A crop's name sorts by itself, not with what follows it in its cell: its badge, or
      // on a phone its tissue and prep (a crop "liver" came after "liver_a", its text being
      // "liverLiver · Chemical" and "_" sorting before letters).
      var name = cell.cloneNode(true);
      name.querySelectorAll(".row-context, .badge").forEach(function (e) { e.remove(); });
      text = name.textContent.trim();
    }
    if (cell.classList.contains("num")) {
      var v = parseFloat(text.replace(/^</, ""));   // "<0.001" sorts as 0.001; "n/a" as NaN
      return { num: isNaN(v) ? null : v };
    }
    return { text: text };
  }

  function compareKeys(a, b, sign) {
    if ("num" in a || "num" in b) {
      var x = "num" in a ? a.num : null, y = "num" in b ? b.num : null;
      if (x === null || y === null) { return x === y ? 0 : (x === null ? 1 : -1); }
      return sign * (x - y);
    }
    return sign * a.text.localeCompare(b.text, undefined, { numeric: true });
  }

  function sortableTables() {
    document.querySelectorAll(".table-block table.results").forEach(function (table) {
      var body = table.tBodies[0];
      if (!table.tHead || !body || body.rows.length < 3 || body.querySelector("td.empty")) { return; }
      var order = Array.prototype.slice.call(body.rows);
      var heads = Array.prototype.slice.call(table.tHead.rows[0].cells);
      heads.forEach(function (th, column) {
        var button = document.createElement("button");
        button.type = "button";
        button.className = "sort";
        while (th.firstChild) { button.appendChild(th.firstChild); }
        th.appendChild(button);
        button.addEventListener("click", function () {
          var sign = th.getAttribute("aria-sort") === "ascending" ? -1 : 1;
          heads.forEach(function (h) { h.removeAttribute("aria-sort"); });
          th.setAttribute("aria-sort", sign > 0 ? "ascending" : "descending");
          var rows = order.map(function (row, i) {
            return { row: row, i: i, key: sortKey(row.cells[column]) };
          });
          rows.sort(function (a, b) { return compareKeys(a.key, b.key, sign) || a.i - b.i; });
          rows.forEach(function (r) { body.appendChild(r.row); });
        });
      });
    });
  }

  // A results table of many rows (the wider suite's hold a hundred) gets a box above it that
  // keeps the rows holding every word typed (case and accents aside) in their names and text
  // cells, not their numbers: "voronoi bile" leaves the Voronoi gap's Bile canaliculus rows. A live line
  // says how many rows are shown. Without script every row is shown.
  var FILTER_MIN_ROWS = 20;

  function filterableTables() {
    document.querySelectorAll(".table-block").forEach(function (block) {
      var table = block.querySelector("table.results");
      var box = block.querySelector(".table-scroll");
      var body = table && table.tBodies[0];
      if (!box || !body || body.rows.length < FILTER_MIN_ROWS || body.querySelector("td.empty")) {
        return;
      }
      var rows = Array.prototype.slice.call(body.rows);
      var words = rows.map(function (row) {
        return fold(Array.prototype.filter.call(row.cells, function (c) {
          return !c.classList.contains("num");
        }).map(function (c) { return c.textContent; }).join(" "));
      });
      var id = "filter-" + block.id;
      var bar = document.createElement("div");
      bar.className = "table-filter";
      var label = document.createElement("label");
      label.htmlFor = id;
      label.textContent = "Show the rows with ";
      var input = document.createElement("input");
      input.type = "search";
      input.id = id;
      input.autocomplete = "off";
      input.spellcheck = false;
      input.placeholder = "words, e.g. a measure or a tissue";
      var count = document.createElement("span");
      count.className = "filter-count";
      count.setAttribute("role", "status");
      bar.appendChild(label);
      bar.appendChild(input);
      bar.appendChild(count);
      block.insertBefore(bar, box);
      input.addEventListener("input", function () {
        var wanted = fold(input.value).split(/\s+/).filter(Boolean);
        var shown = 0;
        rows.forEach(function (row, i) {
          var keep = wanted.every(function (w) { return words[i].indexOf(w) !== -1; });
          row.hidden = !keep;
          shown += keep ? 1 : 0;
        });
        count.textContent = !wanted.length ? "" : shown === 0
          ? "no row holds every word (" + rows.length + " rows)"
          : shown + " of " + rows.length + " rows";
      });
    });
  }

  document.addEventListener("DOMContentLoaded", function () {
    sortableTables();
    filterableTables();
    loadViewer();
    posterNotATabStop();
    document.querySelectorAll("select[data-filter]").forEach(function (s) {
      s.addEventListener("change", function () { applyFilters(); filtersToAddress(); });
    });
    if (document.querySelector("select[data-filter]")) { filtersFromAddress(); applyFilters(); }
    cards().forEach(function (card) {
      var button = card.querySelector(".reveal");
      if (button) { button.addEventListener("click", function () { reveal(card); }); }
      var viewer = card.querySelector("model-viewer");
      if (viewer) {
        viewer.addEventListener("click", function () {
          if (!viewer.getAttribute("src")) { reveal(card); }
        });
      }
      card.querySelectorAll(".channel").forEach(function (b) {
        b.addEventListener("click", function () { selectChannel(card, b); });
      });
    });
    rewriteNeuroglancer();
  });
  // On paper the column definitions are shown: a browser without print rules for a closed
  // <details> (site.css opens them where it can) gets them opened here, and closed again after.
  var openedForPrint = [];
  window.addEventListener("beforeprint", function () {
    openedForPrint = Array.prototype.filter.call(
      document.querySelectorAll("details.definitions:not([open])"),
      function (d) { d.open = true; return true; });
  });
  window.addEventListener("afterprint", function () {
    openedForPrint.forEach(function (d) { d.open = false; });
    openedForPrint = [];
  });
  // A box that scrolls (a wide table, a figure at its legible size, a long equation) is a
  // keyboard stop, so that its hidden part can be reached; one whose content fits is not, so
  // that the Tab key does not stop on a box with nothing to scroll (sixteen such stops on
  // Results at 1280 px). The pages are written with every box a stop: without this script
  // each stays one, which is the safe side.
  function scrollStops() {
    document.querySelectorAll(".table-scroll[role=region], .figure-scroll[role=region], " +
                              ".equation[role=region]").forEach(function (box) {
      var scrolls = box.scrollWidth > box.clientWidth + 1 || box.scrollHeight > box.clientHeight + 1;
      if (scrolls) { box.setAttribute("tabindex", "0"); }
      else if (box !== document.activeElement) { box.removeAttribute("tabindex"); }
    });
  }
  document.addEventListener("DOMContentLoaded", function () {
    scrollStops();
    // A box's content changes its width when an image loads or the window is resized.
    if (window.ResizeObserver) {
      var observer = new ResizeObserver(scrollStops);
      document.querySelectorAll(".table-scroll, .figure-scroll, .equation").forEach(function (box) {
        observer.observe(box);
      });
    }
    window.addEventListener("resize", scrollStops);
  });
  // The search box of every page. The index (static/search-index.js, written by the build from
  // the pages themselves: sitegen/render/search.py) is a classic script, so that it also loads
  // from file://, and it is loaded on the box's first use, not with every page. A section
  // matches when it holds every word of the query (case and accents aside); a word in its
  // heading counts most, one in its page's title next, one in its text least. Results are
  // built from text nodes only: no page text is ever parsed as HTML here.
  var SEARCH_LIMIT = 12;
  var searchIndex = null;
  var searchLoading = false;
  var searchWaiting = [];

  // Case and accents aside. Folding can change a text's length ("é" written as e + accent
  // loses one character, a Hangul syllable gains two), so each folded character also records
  // where in the original it came from: the snippet marks the words where they are.
  function foldOne(ch) {
    return ch.normalize("NFD").replace(/[\u0300-\u036f]/g, "").toLowerCase();
  }

  function fold(text) { return foldMap(text).folded; }

  // Where folded character i came from in the original text (ASCII text folds in place).
  function origin(map, i) { return map.from ? map.from[i] : i; }

  function foldMap(text) {
    if (/^[\x00-\x7f]*$/.test(text)) { return { folded: text.toLowerCase(), from: null }; }
    var folded = "";
    var from = [];
    for (var i = 0; i < text.length; i += 1) {
      var code = text.charCodeAt(i);
      // A surrogate pair is one character: fold it whole.
      var ch = code >= 0xd800 && code < 0xdc00 && i + 1 < text.length ? text.slice(i, i + 2) : text[i];
      var f = foldOne(ch);
      for (var k = 0; k < f.length; k += 1) { from.push(i); }
      folded += f;
      i += ch.length - 1;
    }
    from.push(text.length);
    return { folded: folded, from: from };
  }

  function loadSearchIndex(then) {
    if (searchIndex) { then(); return; }
    searchWaiting.push(then);
    if (searchLoading) { return; }
    searchLoading = true;
    var script = document.createElement("script");
    script.src = document.documentElement.dataset.searchIndex;
    script.onload = function () {
      searchIndex = (window.sitegenSearchIndex || []).map(function (e) {
        return { e: e, h: fold(e.h || ""), p: fold(e.p || ""), t: null };
      });
      searchWaiting.splice(0).forEach(function (f) { f(); });
    };
    script.onerror = function () {
      searchLoading = false;
      searchWaiting = [];
      showCount("The search index could not be loaded.");
    };
    document.head.appendChild(script);
  }

  // An entry's text, folded on first use with its map back to the original.
  function entryText(entry) {
    if (!entry.t) { entry.t = foldMap(entry.e.t || ""); }
    return entry.t;
  }

  function wordScore(entry, word) {
    var score = 0;
    if (entry.h.indexOf(word) >= 0) { score += 10; }
    if (entry.p.indexOf(word) >= 0) { score += 4; }
    var text = entryText(entry).folded;
    if (text.indexOf(word) >= 0) { score += 1 + Math.min(text.split(word).length - 1, 5) * 0.2; }
    return score;
  }

  function searchFor(words) {
    if (!words.length || !searchIndex) { return []; }
    var found = [];
    searchIndex.forEach(function (entry, i) {
      var total = 0;
      for (var k = 0; k < words.length; k += 1) {
        var s = wordScore(entry, words[k]);
        if (!s) { return; }
        total += s;
      }
      found.push({ entry: entry, score: total, i: i });
    });
    found.sort(function (a, b) { return b.score - a.score || a.i - b.i; });
    return found;
  }

  // About 140 characters of the section's text, the words marked: around the shortest stretch
  // that holds every word where one fits the snippet (a section that says "Liver" early and
  // "Rapid HPF" much later showed only the first), else a piece around each word.
  function snippet(entry, words) {
    var text = entry.e.t || "";
    var map = entryText(entry);
    var folded = map.folded;
    var spans = [];     // [start, end) in the original text of each word found in this piece
    var first = -1;
    var places = words.map(function (w) {
      var found = [];
      for (var at = folded.indexOf(w); at >= 0; at = folded.indexOf(w, at + w.length)) {
        found.push([origin(map, at), origin(map, at + w.length)]);
      }
      return found;
    });
    places.forEach(function (found) {
      if (found.length && (first < 0 || found[0][0] < first)) { first = found[0][0]; }
    });
    var best = -1;
    places.forEach(function (found) {
      found.forEach(function (p) {
        // The stretch from this word onwards that holds the next place of every word.
        var end = p[1];
        var whole = places.every(function (other) {
          var next = other.filter(function (q) { return q[0] >= p[0]; })[0];
          if (next) { end = Math.max(end, next[1]); }
          return Boolean(next);
        });
        if (whole && end - p[0] <= 130 && (best < 0 || end - p[0] < best)) {
          best = end - p[0];
          first = p[0];
        }
      });
    });
    // Cut at spaces, so that no word is shown in part; less lead before a stretch of every
    // word, so that the whole stretch fits.
    var windows;
    var seen = places.filter(function (found) { return found.length; });
    if (best < 0 && seen.length > 1) {
      // No stretch that fits holds every word: a shorter piece around the first place of each,
      // joined by an ellipsis, so that the result shows why it matched (the Overview's "hpf"
      // early and "Liver" in a later note showed "hpf" alone).
      var size = Math.max(60, Math.floor(140 / seen.length));
      windows = seen.map(function (found) { return found[0]; })
        .sort(function (x, y) { return x[0] - y[0]; })
        .map(function (p) { return cut(text, p[0], 20, size, p[1] - p[0]); })
        .reduce(function (merged, w) {
          var last = merged[merged.length - 1];
          if (last && w[0] <= last[1]) { last[1] = Math.max(last[1], w[1]); } else { merged.push(w); }
          return merged;
        }, []);
    } else {
      var lead = best >= 0 ? Math.max(0, Math.min(50, 130 - best)) : 50;
      windows = [cut(text, first, lead, 140, best)];
    }
    places.forEach(function (found) {   // every place of every word, as found above
      found.forEach(function (p) {
        var inside = windows.some(function (w) { return p[0] >= w[0] && p[1] <= w[1]; });
        if (inside) { spans.push(p); }
      });
    });
    spans.sort(function (x, y) { return x[0] - y[0] || y[1] - x[1]; });
    var out = document.createElement("span");
    out.className = "search-snippet";
    var end = 0;
    windows.forEach(function (w, n) {
      if (n > 0) { out.appendChild(document.createTextNode(" … ")); }
      else if (w[0] > 0) { out.appendChild(document.createTextNode("… ")); }
      var pos = w[0];
      spans.forEach(function (sp) {
        if (sp[0] < pos || sp[1] > w[1]) { return; }   // inside a word marked already, or beyond
        out.appendChild(document.createTextNode(text.slice(pos, sp[0])));
        var mark = document.createElement("mark");
        mark.textContent = text.slice(sp[0], sp[1]);
        out.appendChild(mark);
        pos = sp[1];
      });
      out.appendChild(document.createTextNode(text.slice(pos, w[1])));
      end = w[1];
    });
    if (end < text.length) { out.appendChild(document.createTextNode(" …")); }
    return out;
  }

  // [start, end) of a piece of ``text`` of about ``length`` characters from ``lead`` before
  // ``first``, cut at spaces so that no word is shown in part, and keeping the ``keep``
  // characters from ``first`` on (a word, or the stretch of every word).
  function cut(text, first, lead, length, keep) {
    var start = first < 0 ? 0 : Math.max(0, first - lead);
    if (start > 0) {
      var space = text.indexOf(" ", start - 1);
      start = space < 0 || space >= first ? start : space + 1;
    }
    var end = Math.min(text.length, start + length);
    if (end < text.length) {
      var back = text.lastIndexOf(" ", end);
      end = back >= Math.max(start, first + Math.max(keep, 1)) ? back : end;
    }
    return [start, end];
  }

  // The count is a live region outside the panel, so that a screen reader hears it as it
  // changes, the panel shown or not.
  function showCount(text) {
    var panel = document.getElementById("sitegen-search-results");
    var count = document.getElementById("sitegen-search-count");
    if (!panel || !count) { return; }
    panel.hidden = false;
    count.textContent = text;
    panel.querySelector(".search-count").textContent = text;
  }

  function closeSearch() {
    var panel = document.getElementById("sitegen-search-results");
    if (panel) { panel.hidden = true; }
  }

  function runSearch() {
    var input = document.getElementById("sitegen-search-input");
    var panel = document.getElementById("sitegen-search-results");
    var list = panel.querySelector("ul");
    var query = input.value.trim();
    list.textContent = "";
    if (!query) {
      document.getElementById("sitegen-search-count").textContent = "";
      closeSearch();
      return;
    }
    if (!searchIndex) {
      showCount("Loading the search index…");
      loadSearchIndex(runSearch);
      return;
    }
    var words = fold(query).split(/\s+/).filter(Boolean);
    var found = searchFor(words);
    var root = document.documentElement.dataset.siteRoot || "./";
    found.slice(0, SEARCH_LIMIT).forEach(function (f) {
      var li = document.createElement("li");
      var a = document.createElement("a");
      a.href = root + f.entry.e.u;
      var title = document.createElement("span");
      title.className = "search-title";
      var page = f.entry.e.p;
      var heading = f.entry.e.h;
      title.textContent = heading && heading !== page ? page + " › " + heading : page;
      a.appendChild(title);
      a.appendChild(snippet(f.entry, words));
      li.appendChild(a);
      list.appendChild(li);
    });
    showCount(found.length === 0 ? "Nothing on this site matches “" + query + "”."
      : found.length > SEARCH_LIMIT ? "The best " + SEARCH_LIMIT + " of " + found.length + " matches:"
      : found.length + (found.length === 1 ? " match:" : " matches:"));
  }

  function searchBox() {
    var form = document.querySelector("form.site-search");
    var input = document.getElementById("sitegen-search-input");
    if (!form || !input || !document.documentElement.dataset.searchIndex) { return; }
    form.hidden = false;
    var panel = document.getElementById("sitegen-search-results");
    var links = function () { return Array.prototype.slice.call(panel.querySelectorAll("a")); };
    var escaped = false;   // Escape closed the results: focusing the box again keeps them closed
    input.addEventListener("focus", function () {
      loadSearchIndex(function () {});
      if (escaped) { escaped = false; return; }
      if (input.value.trim() && panel.hidden) { runSearch(); }
    });
    input.addEventListener("input", runSearch);
    form.addEventListener("submit", function (event) {
      // Enter goes to the best match.
      event.preventDefault();
      var first = links()[0];
      if (first) { window.location.href = first.href; }
    });
    form.addEventListener("keydown", function (event) {
      var all = links();
      var at = all.indexOf(document.activeElement);
      if (event.key === "Escape") {
        closeSearch();
        if (document.activeElement !== input) { escaped = true; input.focus(); }
      } else if (event.key === "ArrowDown" && all.length && !panel.hidden) {
        event.preventDefault();
        all[Math.min(at + 1, all.length - 1)].focus();
      } else if (event.key === "ArrowUp" && at >= 0) {
        event.preventDefault();
        if (at === 0) { input.focus(); } else { all[at - 1].focus(); }
      }
    });
    // The results close when the focus moves to something outside the box (Tab), or a click
    // lands outside it. Not on the box's own blur: a browser that does not focus a link it is
    // clicking (Safari) would close the results under the pointer, before the click.
    document.addEventListener("focusin", function (event) {
      if (!form.contains(event.target)) { closeSearch(); }
    });
    document.addEventListener("click", function (event) {
      if (!form.contains(event.target)) { closeSearch(); }
    });
    // "/" from anywhere but a text field goes to the search box, as on most documentation sites.
    document.addEventListener("keydown", function (event) {
      var t = event.target;
      var typing = t && (t.isContentEditable || /^(INPUT|TEXTAREA|SELECT)$/.test(t.tagName));
      if (event.key === "/" && !typing && !event.ctrlKey && !event.metaKey && !event.altKey) {
        event.preventDefault();
        input.focus();
      }
    });
  }
  document.addEventListener("DOMContentLoaded", searchBox);

  // Back from a crop page, the browser restores the filters' values after DOMContentLoaded:
  // filter again, so that the cards always follow the controls.
  window.addEventListener("pageshow", function () {
    if (document.querySelector("select[data-filter]")) { applyFilters(); }
  });
})();
