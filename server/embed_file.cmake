# cmake -DIN=server/openapi.json -DOUT=openapi_embedded.cpp -P embed_file.cmake
# Embeds the OpenAPI document as a byte array (no raw-string length limits, any content).
file(READ ${IN} hex HEX)
string(REGEX REPLACE "([0-9a-f][0-9a-f])" "0x\\1," bytes "${hex}")
file(WRITE ${OUT} "// Generated from server/openapi.json by server/embed_file.cmake. Do not edit.\n"
  "#include <string>\nnamespace clshade::server {\nnamespace {\nconst unsigned char kDocument[] = {${bytes}0x00};\n}\n"
  "const std::string& openapi_document() {\n"
  "  static const std::string doc(reinterpret_cast<const char*>(kDocument), sizeof(kDocument) - 1);\n"
  "  return doc;\n}\n}  // namespace clshade::server\n")
