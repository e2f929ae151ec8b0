// Makes viser's offline player play the recording embedded in this page, so the page opens from file://
// with nothing beside it. The player reads `?playbackPath=` and fetches it; browsers refuse fetches of
// neighbouring files from file://, so that one fetch is answered from the base64 text of
// <script id="orbit-recording">, through a data: URL (decoded natively, no copy in JavaScript).
(function () {
  var NAME = "embedded-recording.viser";
  var source = document.getElementById("orbit-recording");
  if (!source) return;
  var params = new URLSearchParams(window.location.search);
  if (!params.get("playbackPath")) {
    params.set("playbackPath", NAME);
    window.history.replaceState(null, "", "?" + params.toString() + window.location.hash);
  }
  var fetchOriginal = window.fetch.bind(window);
  window.fetch = function (input, init) {
    var url = typeof input === "string" ? input : (input && input.url) || String(input);
    if (url.indexOf(NAME) !== -1) {
      return fetchOriginal("data:application/octet-stream;base64," + source.textContent.trim());
    }
    return fetchOriginal(input, init);
  };
})();
